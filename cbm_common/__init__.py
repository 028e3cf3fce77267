"""Stage-independent helpers shared by every cbm-pomdp package.

Data flows one way (simulator -> diagnostics -> cbm_pomdp -> analysis); this package sits below all
four, so each of them may import it and it imports none of them. It holds only what every stage
needs in the same form: the input-error type that the CLI turns into exit code 2, atomic file
writes (nothing half-written on failure), seeding from :class:`numpy.random.SeedSequence`, the
posterior-bank format, and the config file's one reader and one writer.

Files: ``errors.py`` (:class:`InputError`, the nearest-name hint), ``atomic.py``, ``seeding.py``,
``labels.py`` (the diagnostic labels H, O, I, B, defined once), ``bank_format.py``, ``memory.py``,
``progress.py``, ``version.py``, ``deprecation.py`` (the one way to retire a name, with its removal
version) and ``config/`` (``sections.py``, ``reader.py``, ``writer.py``: :mod:`cbm_common.config`).
"""

from cbm_common.atomic import atomic_output, check_distinct, check_once, check_writable
from cbm_common.errors import InputError

__all__ = [
    "InputError",
    "as_generator",
    "as_seed_sequence",
    "atomic_output",
    "check_distinct",
    "check_once",
    "check_writable",
    "spawn",
]


def __getattr__(name: str):
    # the seeding helpers import numpy: loaded on first use, so that `cbm --help` does not
    if name in ("as_generator", "as_seed_sequence", "spawn"):
        from cbm_common import seeding

        return getattr(seeding, name)
    raise AttributeError(f"module 'cbm_common' has no attribute {name!r}")
