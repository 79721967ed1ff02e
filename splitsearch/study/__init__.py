"""Study layer: pipeline jobs (the library twins of the CLI commands), run-folder I/O and plots.

May import every layer below it (screen, sim, dp, powertrain, design); only :mod:`splitsearch.cli` imports it.
"""
