"""numba's ``njit`` with its on-disk cache where it can write one (the package's one compiled-code helper)."""

from __future__ import annotations

from numba import njit


def njit_cached(**options):
    """``numba.njit`` with its on-disk cache where numba finds a writable place (the package's
    ``__pycache__``, the user cache folder, ``NUMBA_CACHE_DIR``); where it finds none (a read-only
    install and home) the function is compiled in memory instead of failing at import."""

    def decorate(fn):
        try:
            return njit(cache=True, **options)(fn)
        except RuntimeError as exc:  # "cannot cache function ...: no locator available for file ..."
            if "no locator available" not in str(exc):
                raise
            return njit(cache=False, **options)(fn)

    return decorate
