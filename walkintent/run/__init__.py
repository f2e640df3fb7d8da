"""The run wing: everything that knows a run folder or a config, above the libraries it drives.

* :mod:`~walkintent.run.folder` — a run folder's layout, state and provenance;
* :mod:`~walkintent.run.recipe` — from a config to the run's objects, and a run's network back;
* :mod:`~walkintent.run.fit` — ``fit`` and ``test``;
* :mod:`~walkintent.run.export` — ``export``: the run's best network, int8 on the run's data;
* :mod:`~walkintent.run.source` — a run folder, an export folder or a model file, opened;
* :mod:`~walkintent.run.options` — from command-line choices to a config, then a fit.
"""
