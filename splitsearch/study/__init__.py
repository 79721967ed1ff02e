"""Study layer: the library twins of the CLI commands (:mod:`~splitsearch.study.pipeline`), their typed
jobs and the main job's config (:mod:`~splitsearch.study.jobs`), run-folder I/O with atomic writes
(:mod:`~splitsearch.study.report`) and the funnel and design plots (:mod:`~splitsearch.study.plots`).

May import every layer below it (screen, sim, dp, powertrain, design, base); only :mod:`splitsearch.cli` imports it.
"""
