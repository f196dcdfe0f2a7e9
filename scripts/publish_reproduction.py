"""Publish a finished reproduction into docs/: the report as ``docs/reproduction.md`` (links to
``cases/NAME/`` rewritten to ``reproduction/NAME/``, an optional paragraph under the title), its
``report.json`` as ``docs/reproduction.json``, and each case's ``report.md`` and figures under
``docs/reproduction/NAME/``.

    python scripts/publish_reproduction.py runs/repro --intro "The committed record of ..."
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def publish(out: Path, docs: Path, intro: str | None) -> None:
    report, data = out / "report.md", out / "report.json"
    for path in (report, data):
        if not path.is_file():
            raise SystemExit(f"publish: {path} is missing (is {out} a finished reproduction?)")
    lines = report.read_text().replace("(cases/", "(reproduction/").replace(
        "[cases/", "[reproduction/").splitlines()
    if intro:
        lines[1:1] = ["", intro]
    docs.mkdir(parents=True, exist_ok=True)
    (docs / "reproduction.md").write_text("\n".join(lines) + "\n")
    shutil.copyfile(data, docs / "reproduction.json")
    target = docs / "reproduction"
    for case in sorted((out / "cases").iterdir()):
        if not case.is_dir():
            continue
        into = target / case.name
        into.mkdir(parents=True, exist_ok=True)
        for item in case.iterdir():
            if item.suffix in (".png", ".md"):
                shutil.copyfile(item, into / item.name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the reproduction's output directory")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs")
    parser.add_argument("--intro", help="a paragraph under the report's title")
    args = parser.parse_args(argv)
    publish(args.out, args.docs, args.intro)
    return 0


if __name__ == "__main__":
    sys.exit(main())
