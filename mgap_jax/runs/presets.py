"""Named presets: the TOML configurations shipped with the package (``scripts/configs``)."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from mgap_jax import config as config_module
from mgap_jax.config import Config, ConfigError


def _folder():
    return resources.files("mgap_jax.configs")


def names() -> list[str]:
    """The preset names, sorted."""
    return sorted(p.name[: -len(".toml")] for p in _folder().iterdir() if p.name.endswith(".toml"))


def load(name: str) -> Config:
    """The preset ``name``; a clear error for an unknown one."""
    path = _folder() / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(
            f"preset: unknown preset {name!r} (available: {', '.join(names())}; or give a "
            "path to a .toml config file)"
        )
    data = tomllib.loads(path.read_text())
    data.setdefault("name", name)
    return config_module.from_dict(data)


def describe(name: str) -> str:
    data = tomllib.loads((_folder() / f"{name}.toml").read_text())
    return data.get("description", "")


def resolve(name_or_path: str) -> Config:
    """A preset name or the path of a TOML file."""
    if name_or_path.endswith(".toml") or Path(name_or_path).is_file():
        return config_module.load(name_or_path)
    return load(name_or_path)
