"""What a case runs with: the seeds per case, and a preset's configuration for the reproduction
(:func:`case_config`), with ``--quick``'s reduced budgets.

``--quick`` is a smoke test of the whole chain, not a reproduction: two seeds, at most
:data:`QUICK_EPISODES` episodes per level and region, 200 rollouts and a small GA (the GA's
compilation dominates a quick run; these caps keep it short). The report quotes these numbers
where it marks a quick run's verdicts.
"""

from __future__ import annotations

from typing import Any

from mgap_jax.reproduction.cases import Case
from mgap_jax.runs import presets

DEFAULT_SEEDS = 8
QUICK_SEEDS = 2
# --quick: the budget per level and region, and the GA's caps on the second gene and on the
# basis functions (the GA's compilation dominates a quick run; these keep it short)
QUICK_EPISODES = 600
QUICK_MAX_GENE = 3
QUICK_MAX_BASIS = 100


def case_config(case: Case, seeds: int, quick: bool = False):
    """The configuration a preset case runs: the preset with ``run.seeds = seeds``; with
    ``quick`` the budgets cut to at most :data:`QUICK_EPISODES` episodes per level and region
    (the annealing lengths and Q snapshots cut to fit), 200 PC rollouts, 200 final rollouts and
    a GA with the second gene capped at :data:`QUICK_MAX_GENE`, at most
    :data:`QUICK_MAX_BASIS` basis functions and at most 30 generations (stall 10)."""
    config = presets.load(case.preset)
    changes: dict[str, dict[str, Any]] = {"run": {"seeds": seeds}}
    if quick:
        episodes = min(config.budget.episodes, QUICK_EPISODES)
        learning = {}
        for key in ("epsilon_episodes", "gamma_episodes"):
            if getattr(config.learning, key) > 0.8 * episodes:
                learning[key] = int(0.8 * episodes)
        changes.update(
            budget={"episodes": episodes},
            learning=learning,
            pc={"rollouts": min(config.pc.rollouts, 200)},
            ga={"max_gene": min(config.ga.max_gene, QUICK_MAX_GENE),
                "max_basis": min(config.ga.max_basis or QUICK_MAX_BASIS, QUICK_MAX_BASIS),
                "max_generations": min(config.ga.max_generations, 30),
                "stall_generations": min(config.ga.stall_generations, 10)},
        )
        changes["run"].update(final_rollouts=min(config.run.final_rollouts, 200),
                              q_snapshots=[n for n in config.run.q_snapshots if n <= episodes])
    return config.replace(**changes)
