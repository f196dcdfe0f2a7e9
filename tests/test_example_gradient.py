"""The gradient-based airfoil example (scripts/airfoil_gradient.py) runs as a user runs it, on a
small budget, and improves its design."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # about 12 s on 2 idle cores (one compilation of the gradient), 40 s loaded
def test_airfoil_gradient_meets_the_target_lift():
    env = {**os.environ, "MGAP_CACHE_DIR": ""}
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "airfoil_gradient.py"),
                          "--steps", "100", "--panels", "40", "--target", "0.8"], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    first, last = (float(v) for v in re.search(r"objective (\S+) -> (\S+)", out.stdout).groups())
    assert last < 0.05 * first
    cl = float(re.search(r"final cl (\S+)", out.stdout).group(1))
    assert cl == pytest.approx(0.8, abs=0.01)
