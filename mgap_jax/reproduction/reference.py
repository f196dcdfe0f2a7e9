"""What the dissertation reports, per case: the one place its numbers are kept.

``REFERENCES`` maps a case (a preset's name, or a Ch. IV case's) to the dissertation's figures for
it: where they come from, the Regions Of Interest per level (as ``[[lower, upper], ...]`` per
state, in the problem's units), the state counts, the episodes, the choices of the GA and a note
on why a run of this package may differ. The reproduction reads them through a case's checks
(:mod:`mgap_jax.reproduction.cases`, ``Check.ref``) and the SPEC-RESULTS rows
(:mod:`mgap_jax.reproduction.spec`, whose text is filled in from here).

:func:`compare` and :func:`for_name` make the dissertation's block of a single
run's ``summary.json`` (:mod:`mgap_jax.reproduction.dissertation`); the report layer writes
that block into the run's ``report.md`` (:func:`mgap_jax.report.markdown.dissertation_lines`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

# ----------------------------------------------------------------------------- per preset

_AIRFOIL_NOTE = (
    "The level-1 pseudo-goals are the h = 0.5 vertices with cl within 0.3 +- 0.025. The ridge "
    "cl = 0.3 runs between the camber vertices 2.0 and 2.5 % all along the thickness range, and "
    "at most thicknesses cl at both vertices misses that band by a few thousandths (with 160 "
    "panels, at thickness 12-16.5 %: cl = 0.260-0.274 at camber 2.0 % and 0.325-0.342 at "
    "2.5 %). Whether a thickness column has a pseudo-goal therefore depends on cl to a fraction "
    "of a per cent: where this panel code differs slightly from the dissertation's, columns lose "
    "their pseudo-goals and the level-2 region splits or shrinks along thickness (the spans of "
    "the pseudo-goals are listed above). Along camber, where the ridge is, the regions agree."
)

_WING_NOTE = (
    "The single-resolution count is the finest grid the parameters give: h3 = h1 / 4 = "
    "(0.25 m, 0.125 m, 0.125 m, 1.25 deg) over 5-12 m x 2-4 m x 0.5-2 m x 0-25 deg, 29 x 17 x "
    "13 x 21 = 134,589 vertices. The dissertation's Table XXXV gives 69,615 = 15 x 17 x 13 x 21, "
    "which is a finest span spacing of 0.5 m (SPEC-ENVS 6.3). Its wing model, and so where "
    "(CL/CD)max lies and which vertices are within gr of it, is not given beyond the method. "
    "Table XXXIV's level-1 spacings (1 m, 0.5 m, 0.5 m, 5 deg) give 8 x 5 x 4 x 6 = 960 "
    "level-1 vertices, more than the 927 states Table XXXV counts over all three levels: the "
    "dissertation's level-1 grid was not Table XXXIV's (a 2 m span spacing, 480 vertices, fits "
    "its counts), so its state and pair counts are not this grid's."
)

_THERMAL_FIELD_NOTE = (
    "The dissertation lists where its thermals lay (Tables XLV, XLIX, LIII) but not their "
    "strengths or radii; the presets place the updrafts at those centres (the 3-D GA presets, "
    "whose own field is not tabulated, take Table LIII's) with Allen's mean radius (rgain = 1) "
    "and velocity gains chosen from the text: the thermals it refines to the finest level peak "
    "at its stated goal wg (4 or 5 m/s), the others have Allen's mean gain (2.74 m/s at 300 m; "
    "the text's '< 1 m/s' for Table XLV's (c) and (e) cannot hold with the level-2 regions it "
    "learns there). Where the package's clustering, and its rule that a region without a goal "
    "vertex is not learned, part from the dissertation's, the regions and state counts differ: "
    "Table XLIX's merged pair (c) splits into two regions here, and of Table LIII's pair (b) the "
    "thermal at (100, 415) joins (a) while the one at (735, 170) has no level-2 goal vertex "
    "(2.49 against 2.50 m/s). Its totals of episodes allowed (90000, 85000, 80000) are not the "
    "sums of its per-level allowances (45000, 40000, 35000)."
)

_AIRFOIL_REGIONS = {
    2: [[[10.0, 18.0], [2.0, 3.0]]],
    3: [[[10.0, 18.0], [2.1, 2.5]]],
}

REFERENCES: dict[str, dict[str, Any]] = {
    "airfoil-aag-pc": {
        "source": "Ch. VIII.3 (Table XXVI, Fig. 48); SPEC-RESULTS Ch. VIII, AAG + PC",
        "regions": _AIRFOIL_REGIONS,
        "states_multi": 8129,
        "states_single": 100651,
        "episodes_used": 10800,
        "episodes_allowed": 15000,
        "note": _AIRFOIL_NOTE,
    },
    "airfoil": None,  # filled below: the alias of airfoil-aag-pc
    "airfoil-aag": {
        "source": "Ch. VIII.2 (Table XXVIII); SPEC-RESULTS Ch. VIII, AAG kept knowledge, gradient",
        "regions": _AIRFOIL_REGIONS,
        "states_multi": 8881,
        "states_single": 100651,
        "pairs_multi": 35524,
        "pairs_single": 402604,
        "episodes_allowed": 15000,
        "final_success": 0.99,
        "note": _AIRFOIL_NOTE,
    },
    "airfoil-mgap": {
        "source": "Ch. VIII.4 (Table XXX); SPEC-RESULTS Ch. VIII, MGAP",
        "regions": _AIRFOIL_REGIONS,
        "states_single": 100651,
        "episodes_used": 8600,
        "episodes_allowed": 15000,
        "stored_numbers": 1635,
        "note": _AIRFOIL_NOTE,
    },
    "airfoil-aag-restart": {
        "source": "Ch. VIII.2.a; SPEC-RESULTS Ch. VIII, AAG restarted per level, sparse reward",
        "episodes_allowed": 90000,
        "outcome": "fails: the agent gets stuck in regions without a goal",
    },
    "airfoil-q-cl": {
        "source": "Ch. VIII.1.a case 1 (Tables XVI-XVIII, Fig. 28-31)",
        "vertices": 4131,
        "outcome": "90 % success by 1600 episodes, about 100 % by 2600",
    },
    "airfoil-q-cd": {
        "source": "Ch. VIII.1.a case 2 (Table XVI, Fig. 32-35)",
        "vertices": 4131,
        "outcome": "90 % success by 600 episodes, about 100 % by 2000; a narrower goal region",
    },
    "airfoil-q-cm": {
        "source": "Ch. VIII.1.a case 3 (Table XVI, Fig. 36-39)",
        "vertices": 4131,
        "outcome": "90 % by 1400 episodes, about 100 % by 1600; two small goal regions",
    },
    "airfoil-spacing": {
        "source": "Ch. VIII.1.b (Tables XIX, XX, Fig. 40-44)",
        "non_goal_states": {"h = 0.10": 3379, "h = 0.25": 530, "h = 0.50": 153,
                            "h = 1.00": 45},
        "outcome": "annealed epsilon best: 96-100 % success within 200 (h = 1) to 800 "
                   "(h = 0.1) episodes",
    },
    "airfoil-4d": {
        "source": "Ch. VIII.1.c (Tables XXI-XXV, Fig. 45-47)",
        "episodes_allowed": 10000,
        "outcome": "92-96 % success for the four goals (evaluated with 5 % random actions); the "
                   "series meets every goal within a few decisions",
    },
    "thermal-2d": {
        "source": "Ch. X.C.1.b (Table XLI, one thermal, AAG + PC); SPEC-RESULTS Ch. X",
        "states_multi": 2539,
        "pairs_multi": 10156,
        "pairs_single": 1004004,
        "states_single": 251001,
        "episodes_used": 1600,
        "episodes_allowed": 15000,
    },
    "wing-aag-pc": {
        "source": "Ch. IX.C.1 (Tables XXXIV, XXXV, Fig. 60); SPEC-RESULTS Ch. IX, AAG + PC",
        "states_multi": 927,
        "pairs_multi": 7416,
        "states_single": 69615,
        "pairs_single": 556920,
        "episodes_used": 2200,
        "episodes_allowed": 15000,
        "outcome": "100 % success within 200 episodes on level 1 (stopped at 800), within 400 on "
                   "levels 2 and 3 (stopped at 600 and 800): 2200 of 15000 episodes",
        "note": _WING_NOTE,
    },
    "wing-ga-pc": {
        "source": "Ch. IX.C.2 (Table XXXVI); SPEC-RESULTS Ch. IX, GA + PC",
        "outcome": "final genomes 1000110 for six actions (linear RBFs, 8^4 = 4096 centres) and "
                   "1000100 for two (6^4 = 1296 centres), with the second gene capped at 6",
    },
    "wing-mgap": {
        "source": "Ch. IX.C (not run): the dissertation's GA ran out of memory computing the "
                  "regression matrix on the wing",
        "states_single": 69615,
        "episodes_allowed": 15000,
        "note": _WING_NOTE,
    },
}
REFERENCES.update({
    "ch4-quadratic-exact": {
        "source": "Ch. IV.C.1.a (Eq. 4.11, Table III, Fig. 7); SPEC-RESULTS Ch. IV",
        "genome": "0111001",
        "genome_description": "cubic spline interpolation, 11 knots",
        "fitness": 6.48e-29,
        "generations": 51,
    },
    "ch4-quadratic-noisy": {
        "source": "Ch. IV.C.1.b (Eq. 4.12-4.13, Fig. 8); SPEC-RESULTS Ch. IV",
        "genome": "0000010",
        "genome_description": "polynomial of degree 2",
        "fitness": 1.34e-26,
        "generations": 51,
        "note": "The printed fitness is far below the variance of N(0, 0.001) noise (1e-6), "
                "which no fit of the noisy data can beat without following the noise; it is "
                "reported as printed.",
    },
    "ch4-rosenbrock-exact": {
        "source": "Ch. IV.C.2.a (Fig. 10); SPEC-RESULTS Ch. IV",
        "genome": "0000100",
        "genome_description": "polynomial of degree 4",
        "fitness": 2.23e-23,
        "generations": 51,
    },
    "ch4-rosenbrock-noisy": {
        "source": "Ch. IV.C.2.b (Fig. 11); SPEC-RESULTS Ch. IV",
        "genome": "0001111",
        "genome_description": "polynomial of degree 15",
        "fitness": 9.03e-7,
        "generations": 51,
    },
    "pendulum-q": {
        "source": "Ch. VII.C.1 (Fig. 18, 19); SPEC-RESULTS Ch. VII, Q-only controller",
        "max_abs_theta_deg_after_5s": 2.0,
        "theta_min_deg_after_5s": -1.0,
        "theta_max_deg_after_5s": 2.0,
        "theta_swing_deg_after_5s": 3.0,
        "max_abs_theta_dot_deg_after_5s": 8.0,
        "runs_fell": 0,
        "outcome": "balances within |theta| <= 2 deg for 300 s but oscillates between about -1 "
                   "and +2 deg, theta_dot approaching 8 deg/s",
    },
    "pendulum-aag": {
        "source": "Ch. VII.C.2 (Fig. 22, 23); SPEC-RESULTS Ch. VII, AAG controller",
        "max_abs_theta_deg_after_5s": 0.3,
        "max_abs_theta_dot_deg_after_5s": 0.5,
        "runs_fell": 0,
        "outcome": "|theta| <= 0.3 deg within 5 s and |theta_dot| < 0.5 deg/s for the rest of "
                   "the 300 s (6000 steps)",
    },
    "airfoil-aag-sparse": {
        "source": "Ch. VIII.3.b (Fig. 49): AAG, knowledge kept, sparse reward",
        "episodes_allowed": 15000,
        "outcome": "more promising than restarting: the policy leads to the goal from most of "
                   "the space, with a few small areas and one large area where the agent gets "
                   "stuck",
    },
    "thermal-2d-pc": {
        "source": "Ch. X.C.1.a (one thermal, PC); SPEC-RESULTS Ch. X",
        "episodes_used": 800,
        "episodes_allowed": 5000,
    },
    "thermal-2d-mgap": {
        "source": "Ch. X.C.1.c (Tables XLII, XLIII, Fig. 72); SPEC-RESULTS Ch. X, one thermal "
                  "MGAP",
        "regions": {2: [[[0.0, 200.0], [500.0, 700.0]]], 3: [[[40.0, 140.0], [540.0, 640.0]]]},
        "states_multi": 2783,
        "pairs_multi": 11132,
        "episodes_used": 2400,
        "episodes_allowed": 15000,
        "episode_reduction": 0.84,
        "stored_numbers": 1362,
        "final_families": "cubic RBF",
        "note": "The stored numbers are those of the final level's approximation (Table XLIII: "
                "425 distinct centres + 937 weights); the package counts every action's "
                "centres and weights.",
    },
    "thermal-2d-multi-pc": {
        "source": "Ch. X.C.2.a (several thermals, PC); SPEC-RESULTS Ch. X",
        "episodes_used": 1200,
        "episodes_allowed": 5000,
    },
    "thermal-2d-multi": {
        "source": "Ch. X.C.2.b (Tables XLIV-XLVI, Fig. 82); SPEC-RESULTS Ch. X, five thermals "
                  "AAG + PC",
        "states_multi": 7845,
        "states_single": 251001,
        "episodes_used": 5600,
        "episodes_allowed": 90000,
        "episode_reduction": 0.937,
        "rois_per_level": [1, 5, 3],
        "episodes_per_roi": [1400, 600, 400],
        "episodes_per_level": [1400, 3000, 1200],
        "episodes_allowed_per_level": [5000, 25000, 15000],
        "note": _THERMAL_FIELD_NOTE,
    },
    "thermal-2d-multi-mgap": {
        "source": "Ch. X.C.2.c (Tables XLVII-L, Fig. 86); SPEC-RESULTS Ch. X, several thermals "
                  "MGAP",
        "states_multi": 10796,
        "episodes_used": 5000,
        "episodes_allowed": 85000,
        "episode_reduction": 0.94,
        "rois_per_level": [1, 4, 3],
        "episodes_per_roi": [1400, 600, 400],
        "episodes_per_level": [1400, 2400, 1200],
        "episodes_allowed_per_level": [5000, 20000, 15000],
        "note": _THERMAL_FIELD_NOTE,
    },
    "thermal-3d": {
        "source": "Ch. X.C.3.a (Tables LII-LIV, Fig. 93); SPEC-RESULTS Ch. X, 3-D AAG + PC",
        "states_multi": 4679,
        "states_single": 62197,
        "episodes_used": 6600,
        "episodes_allowed": 80000,
        "episode_reduction": 0.918,
        "rois_per_level": [1, 4, 2],
        "episodes_per_roi": [2200, 800, 600],
        "episodes_per_level": [2200, 3200, 1200],
        "episodes_allowed_per_level": [5000, 20000, 10000],
        "note": _THERMAL_FIELD_NOTE,
    },
    "thermal-3d-ga-full": {
        "source": "Ch. X.C.3.b (Table LV, Fig. 95); SPEC-RESULTS Ch. X, 3-D GA + PC",
        "episodes_used": 1600,
        "episodes_allowed": 5000,
        "episode_reduction": 0.68,
        "final_families": "linear interpolation",
        "outcome": "four actions by linear interpolation on 16^3 = 4096 nodes, two by linear "
                   "RBFs on 14^3 = 2744 and 15^3 = 3375 centres (Table LV); 100 % success "
                   "within 600 episodes, PC stopped learning at 1600",
        "note": _THERMAL_FIELD_NOTE,
    },
})
REFERENCES["thermal-3d-ga"] = {
    **REFERENCES["thermal-3d-ga-full"],
    "source": "Ch. X.C.3.b (Table LV, Fig. 95; the dissertation's genes reach 14: the cap of 6 "
              "is this preset's); SPEC-RESULTS Ch. X, 3-D GA + PC",
}
# The share of the level-1 vertices in the goal of Ch. VIII.1.a case 1 (Table XX: 3379 of 4131
# non-goal at h = 0.1); cases 2 and 3 add conditions to case 1's, so theirs is at most this.
_AIRFOIL_GOAL_FRACTION = round(1.0 - 3379 / 4131, 4)
_RIDGE_CAMBER = 2.4  # the cl = 0.3 ridge, "~2.4 %" of camber along every thickness (Ch. VIII.2-4)

_EXTRA = {  # figures added to the entries above (SPEC-RESULTS), beside the counts
    "airfoil-q-cl": {"episodes_allowed": 5000, "episodes_to_90": 1600, "episodes_to_100": 2600,
                     "final_success": 1.0, "non_goal_states": 3379,  # Table XX: this problem
                     "goal_fraction": _AIRFOIL_GOAL_FRACTION},
    "airfoil-q-cd": {"episodes_allowed": 5000, "episodes_to_90": 600, "episodes_to_100": 2000,
                     "final_success": 1.0, "goal_fraction": _AIRFOIL_GOAL_FRACTION},
    "airfoil-q-cm": {"episodes_allowed": 5000, "episodes_to_90": 1400, "episodes_to_100": 1600,
                     "final_success": 1.0, "goal_regions": 2,
                     "goal_fraction": _AIRFOIL_GOAL_FRACTION},
    "airfoil-spacing": {"episodes_to_95_anneal": {"h = 1.00": 200, "h = 0.10": 800},
                        "success_anneal": [0.96, 1.0], "best_schedule": "anneal epsilon",
                        "episodes_to_95_explore_max": 5000,
                        "episodes_to_95_anneal_gamma_max": 3000,
                        "goal_fraction": _AIRFOIL_GOAL_FRACTION},
    "airfoil-4d": {"success_range": [0.92, 0.96], "random_actions": 0.05},  # L6522-6528
    "airfoil-aag": {"episodes_to_98": [400, 400, 1200], "ridge_camber": _RIDGE_CAMBER},
    "airfoil-aag-pc": {"episode_reduction": 0.28, "episodes_per_level": [5000],
                       "episodes_to_100": [200], "pairs_multi": 32516,  # Table XXIX
                       "pairs_single": 402604, "ridge_camber": _RIDGE_CAMBER},
    # Ch. VIII.4: levels of 2400, 1200 and 5000 episodes (8600; "3600" is the count at the end
    # of level 2, Fig. 56), 100 %, 100 % and 96 % success at their ends
    "airfoil-mgap": {"episode_reduction": 0.426, "episodes_per_level": [2400, 1200, 5000],
                     "success_per_level": [1.0, 1.0, 0.96], "states_multi": 8129,  # Table XXXI
                     "pairs_multi": 32516, "stored_reduction": 0.95,
                     "first_families": "linear RBF", "final_families": "cubic RBF",
                     "genomes_level1": "1001111",
                     # Table XXX, level 2: 1001111 twice, 1011111 twice (a tie)
                     "level2_families": ["linear RBF", "cubic RBF"],
                     "final_success_approximation": 0.96,
                     "stored_numbers_all_levels": 3947, "stored_reduction_all_levels": 0.87,
                     "ridge_camber": _RIDGE_CAMBER},
    "thermal-2d": {"episode_reduction": 0.89},
    # Tables XLII, XLIII: level 1 three linear RBFs and one cubic; 1362 of 11132 (87 % less) for
    # the final level, 3839 (65 % less) for all levels; 100 % success at the end
    "thermal-2d-mgap": {"first_families": "linear RBF", "stored_reduction": 0.87,
                        "stored_numbers_all_levels": 3839, "stored_reduction_all_levels": 0.65,
                        "final_success_approximation": 1.0},
    "thermal-2d-multi": {"pairs_multi": 31380, "pairs_single": 1004004,  # Table XLIV
                         "thermals_level3": {"refined": ["a", "b", "d"], "positions": {  # XLV
                             "a": [[430, 530]], "b": [[770, 405]], "c": [[80, 595]],
                             "d": [[595, 110]], "e": [[255, 920]]}}},
    # Tables XLVII, XLVIII: cubic RBFs (level 1: three of four); 1280 of 43184 (97 % less) for
    # the final level, 3683 (91 % less) for all levels; level 2 > 98 %, level 3 "converges
    # almost immediately"
    "thermal-2d-multi-mgap": {"pairs_multi": 43184, "stored_numbers": 1280,
                              "stored_reduction": 0.97, "stored_numbers_all_levels": 3683,
                              "stored_reduction_all_levels": 0.91, "first_families": "cubic RBF",
                              "final_families": "cubic RBF",
                              "final_success_approximation": [0.98, 1.0],
                              "thermals_level3": {"refined": ["a", "b", "c"], "positions": {
                                  "a": [[80, 395]], "b": [[410, 545]],  # Table XLIX
                                  "c": [[575, 220], [755, 335]], "d": [[235, 885]]}}},
    "thermal-3d": {"pairs_multi": 28074, "pairs_single": 373182,  # Table LII
                   "thermals_level3": {"refined": ["c", "d"], "positions": {  # Table LIII
                       "a": [[255, 380]], "b": [[100, 415], [735, 170]], "c": [[80, 745]],
                       "d": [[585, 850]]}}},
    "thermal-3d-ga-full": {"episodes_to_100": [600], "final_success_approximation": 1.0},
    "wing-aag-pc": {"episode_reduction": 0.85, "episodes_per_level": [800, 600, 800],
                    "episodes_to_100": [200, 400, 400]},
    # Table XXXVI: 1000110 (8^4 = 4096 centres) for six actions, 1000100 (6^4 = 1296) for two
    "wing-ga-pc": {"episodes_used": 800, "episodes_allowed": 5000, "episode_reduction": 0.84,
                   "final_families": "linear RBF", "centres": [1296, 4096],
                   "final_success_approximation": 1.0},
}
for _name, _figures in _EXTRA.items():
    REFERENCES[_name].update(_figures)
REFERENCES["thermal-3d-ga"].update(episodes_to_100=[600], final_success_approximation=1.0)
REFERENCES["airfoil"] = REFERENCES["airfoil-aag-pc"]

_COUNTS = ("states_multi", "states_single", "pairs_multi", "pairs_single", "episodes_used",
           "episodes_allowed", "final_success", "stored_numbers", "vertices")


def for_name(name: str) -> dict[str, Any] | None:
    """The dissertation's figures for the preset ``name`` (``None`` when it has none)."""
    return REFERENCES.get(name)


def compare(summary: Mapping[str, Any]) -> dict[str, Any] | None:
    """The run's regions and counts beside the dissertation's, for ``summary.json``."""
    ref = for_name(summary.get("name", ""))
    if ref is None:
        return None
    source = summary.get("median", {})
    out: dict[str, Any] = {"source": ref["source"]}
    for key in _COUNTS:
        if key in ref:
            ours = source.get(key, summary.get(key))
            out[key] = {"dissertation": ref[key], "this_run": ours}
    if "regions" in ref:
        levels = {}
        for level in summary.get("levels", []):
            number = level["level"]
            if number < 2:
                continue
            ours = [[[lo, hi] for lo, hi in zip(r["lower"], r["upper"], strict=True)]
                    for r in level["rois"]]
            levels[str(number)] = {"dissertation": ref["regions"].get(number, []),
                                   "this_run": ours}
        for number, boxes in ref["regions"].items():
            levels.setdefault(str(number), {"dissertation": boxes, "this_run": []})
        out["regions"] = levels
    for key in ("outcome", "note"):
        if key in ref:
            out[key] = ref[key]
    return out
