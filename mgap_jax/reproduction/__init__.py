"""The reproduction of the dissertation: its reported values, the spec rows, the cases, the verdict
rules, the runner and the report.

The layer sits above every other one but the ``mgap`` command (:mod:`mgap_jax.cli`); one concept
a module, each importing only the ones before it in this list:

=================  ==============================================================================
``reference``      what the dissertation reports per case: the one place its numbers are kept
``spec``           the SPEC-RESULTS rows, their text filled in from ``reference``
``rules``          the verdict rules, one function each, and ``judge`` choosing one by its name
``cases``          the case table: what each case runs and which figures it checks, by which rule
``budgets``        the seeds per case and a preset's configuration, with ``--quick``'s budgets
``figure_text``    how the report writes a figure (per cent, counts, boxes, a missing value)
``reasons``        the likely reasons for a difference, filled in with what was measured
``measurement``    the figures of a finished case's record, per kind of run
``comparison``     a case's rows: each check beside the dissertation's value, judged
``dissertation``   the dissertation's block of a run's ``summary.json`` (``annotate``)
``runner``         running one case: its run, saved, and the measurements its summary lacks
``report``         ``report.json`` and ``report.md``
``reproduce``      the reproduction directory: the loop over its cases, resuming, the report
``progress``       the progress bar
``command``        ``mgap reproduce`` (``add_parser``, ``main``); ``__main__`` runs ``main``
=================  ==============================================================================

This ``__init__`` imports none of them: layers below still import ``reference`` (a run's
``summary.json`` compares itself with the dissertation), and importing the package must not pull
the runner, which imports those layers, into their import.
"""
