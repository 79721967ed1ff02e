"""Typed errors. Library code raises these; only ``cli.py`` turns them into messages and exit codes."""


class SplitsearchError(Exception):
    """Base class of every error splitsearch raises on purpose (bad input, not a bug)."""


class DesignCodeError(SplitsearchError, ValueError):
    """A design code that does not describe a valid set of gear connections."""


class ConfigError(SplitsearchError, ValueError):
    """A configuration file or option value outside what is allowed."""


class InputTableError(SplitsearchError, FileNotFoundError):
    """A stage's input table is missing or unreadable."""


class OutputError(SplitsearchError, OSError):
    """The run folder cannot be created or written."""


class SingularDesignError(SplitsearchError, ValueError):
    """A design whose kinematic sub-matrices are singular (at the given gear ratios or generically)."""


class MemoryLimitError(SplitsearchError, ValueError):
    """A run whose grids would need more memory than the limit (:mod:`splitsearch.memory`)."""


class WorkerDiedError(SplitsearchError, RuntimeError):
    """A worker process of a parallel map died (killed, or out of memory); exit code 1, not 2: not bad input."""
