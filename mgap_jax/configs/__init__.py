"""Preset configurations (TOML) for every dissertation case."""
