"""Function approximation chosen by the GA (Lampton 2009, Ch. IV), for any data set.

:func:`fit` computes the fitness of every genome of Table II on the data in one compiled call
(:func:`mgap_jax.core.basis.fitness_table`), runs the GA of :mod:`mgap_jax.core.genetic` on that
table,
and fits the winning genome. By default the fitness is the leave-one-out (PRESS) error, so a
fit is judged on points it was not fitted to and an interpolant cannot win by being exact on
its data, and the smallest genome within 5 % of the best wins (``parsimony``, Ch. XII items
5-6); ``fitness="mse"`` is the dissertation's Eq. 4.8 (the Ch. IV illustrations). The result
carries the genome, its meaning in words, the error on the data and left out, the number of
stored numbers and the GA's per-generation history (best and mean fitness, average distance
between individuals), as Fig. 7-12 of the dissertation show it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from mgap_jax.core import basis, genetic

DEFAULT_PARSIMONY = 0.05


@dataclass(frozen=True)
class Approximation:
    """The GA's chosen approximation of one data set.

    Attributes:
      fit: the fitted basis (:class:`mgap_jax.core.basis.Fit`), with ``predict``.
      genome: the bit string (``"0000010"``: polynomial of degree 2).
      family: the basis family in words.
      size: the second gene ``b`` (degree, order, or knots/centres per axis minus 2).
      fitness: the chosen genome's fitness (``fitness_kind``) before the parsimony tie-break.
      parameters: the numbers the approximation stores (:func:`mgap_jax.core.basis.n_parameters`).
      generations: generations the GA ran after the initial population.
      best_history, mean_history, distance_history: per generation (index 0: the initial
        population), of the table the GA minimised.
      fitness_kind: ``"press"`` or ``"mse"``.
      training_mse: mean squared error on the fitted points.
      held_out_mse: leave-one-out mean squared error (``inf`` for a fit that interpolates a
        point, which predicts nothing it was not given).
    """

    fit: basis.Fit
    genome: str
    family: str
    size: int
    fitness: float
    parameters: int
    generations: int
    best_history: np.ndarray
    mean_history: np.ndarray
    distance_history: np.ndarray
    fitness_kind: str = basis.DEFAULT_FITNESS
    training_mse: float = math.nan
    held_out_mse: float = math.nan

    def predict(self, points) -> np.ndarray:
        return np.asarray(self.fit.predict(points))

    def describe(self) -> str:
        return self.fit.describe()

    def as_dict(self) -> dict:
        def finite(value: float):
            return value if math.isfinite(value) else None

        return {
            "genome": self.genome,
            "family": self.family,
            "size": self.size,
            "fitness": finite(self.fitness),
            "fitness_kind": self.fitness_kind,
            "training_mse": finite(self.training_mse),
            "held_out_mse": finite(self.held_out_mse),
            "parameters": self.parameters,
            "description": self.describe(),
            "generations": self.generations,
        }


def fit(x, y, key=None, *, seed: int = 0, max_gene: int = 15, max_basis: int | None = None,
        allow_underdetermined: bool = True, size_penalty: float = 0.0,
        fitness: str = basis.DEFAULT_FITNESS, parsimony: float = DEFAULT_PARSIMONY,
        config: genetic.GAConfig = genetic.DEFAULT_CONFIG) -> Approximation:
    """Choose and fit the approximation of ``y`` over the points ``x`` with the GA.

    Args:
      x: ``(n, N)`` (or ``(n,)``) coordinates of the data.
      y: ``(n,)`` values.
      key: PRNG key of the GA (``jax.random.key(seed)`` when omitted).
      max_gene, max_basis: caps; genomes past them get infinite fitness and are never chosen.
      allow_underdetermined: allow fits with more unknowns than points (minimum norm).
      size_penalty: added to the fitness per stored number (the dissertation's Rec. 5).
      fitness: ``"press"`` (leave-one-out error, default) or ``"mse"`` (Eq. 4.8).
      parsimony: the smallest genome within ``1 + parsimony`` times the best fitness wins
        (0: the best alone).
      config: the GA settings (Table I by default).

    Returns:
      The :class:`Approximation` of the best genome found.
    """
    x = np.asarray(x)
    if x.ndim == 1:
        x = x[:, None]
    if fitness == "policy":
        raise ValueError('fitness: "policy" scores the action tables of a controller; a data '
                         'set is fitted with "press" or "mse"')
    basis.check_fitness_options(fitness, size_penalty, parsimony)
    key = jax.random.key(seed) if key is None else key
    options = dict(max_gene=max_gene, max_basis=max_basis,
                   allow_underdetermined=allow_underdetermined)
    raw = np.asarray(basis.fitness_table(x, y, fitness=fitness, **options), np.float64)
    table = basis.penalise(raw, x.shape[1], size_penalty=size_penalty, parsimony=parsimony)
    result = genetic.run(key, table, config)
    index = int(basis.parsimonious(raw, result.best_index, x.shape[1],
                                   size_penalty=size_penalty, parsimony=parsimony))
    chosen = basis.fit(x, y, index)
    held_out = (raw[index] if fitness == "press"
                else float(basis.held_out_mse(x, np.asarray(y)[None, :], index)[0]))
    return Approximation(
        fit=chosen,
        genome=basis.genome_bits(index),
        family=basis.FAMILY_NAMES[index // basis.N_SIZES],
        size=index % basis.N_SIZES,
        fitness=float(raw[index]),
        parameters=int(basis.n_parameters(index, x.shape[1])),
        generations=int(result.generations),
        best_history=np.asarray(result.best_history),
        mean_history=np.asarray(result.mean_history),
        distance_history=np.asarray(result.distance_history),
        fitness_kind=fitness,
        training_mse=float(chosen.mse),
        held_out_mse=float(held_out),
    )


def read_data(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A data file: CSV (comma- or whitespace-separated, ``#`` comments, an optional header
    line) or NPZ (arrays ``x`` and ``y``, or one 2-D array); the last column holds the values,
    the others the coordinates."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"data: no such file {str(path)!r}")
    if path.suffix == ".npz":
        with np.load(path) as archive:
            if "x" in archive and "y" in archive:
                x, y = np.asarray(archive["x"], float), np.asarray(archive["y"], float)
                return (x[:, None] if x.ndim == 1 else x), y
            table = np.asarray(archive[archive.files[0]], float)
    else:
        text = path.read_text().splitlines()
        rows = [line for line in text if line.strip() and not line.lstrip().startswith("#")]
        delimiter = "," if rows and "," in rows[0] else None
        try:
            float((rows[0].split(delimiter) if rows else ["x"])[0])
        except ValueError:
            rows = rows[1:]  # a header line
        try:
            table = np.loadtxt(rows, delimiter=delimiter, ndmin=2)
        except ValueError as error:
            raise ValueError(f"data: {path} is not a table of numbers ({error})") from None
    if table.ndim != 2 or table.shape[1] < 2:
        raise ValueError(
            f"data: expected at least two columns (coordinates, then values), got shape "
            f"{table.shape}"
        )
    return table[:, :-1], table[:, -1]
