"""Stage-independent helpers shared by every cbm-pomdp package.

Data flows one way (simulator -> diagnostics -> cbm_pomdp -> analysis); this package sits below all
four, so each of them may import it and it imports none of them. It holds only what every stage
needs in the same form: the input-error type that the CLI turns into exit code 2, atomic file
writes (nothing half-written on failure), and seeding from :class:`numpy.random.SeedSequence`.
"""

from cbm_common.atomic import atomic_output, check_writable
from cbm_common.errors import InputError
from cbm_common.seeding import as_generator, as_seed_sequence, spawn

__all__ = [
    "InputError",
    "as_generator",
    "as_seed_sequence",
    "atomic_output",
    "check_writable",
    "spawn",
]
