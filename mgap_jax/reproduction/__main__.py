"""``python -m mgap_jax.reproduction ARGS``: ``mgap reproduce ARGS`` on its own."""

import sys

from mgap_jax.reproduction.command import main

sys.exit(main())
