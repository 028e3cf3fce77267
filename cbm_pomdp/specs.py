"""Policy specs: the ``KIND[:key=value,...]`` strings of the command line and of studies.

:data:`POLICY_KINDS` is the literal table of the built-in kinds (``tbr:tau=4``, ``tbi:tau=1``, ``cbr0``,
``cbr1:eta=0.4``, ``cbr2:eta=0.4``, ``rtf``, ``oracle``, ``pomdp[:file=PATH]``); :func:`parse_policy_spec`
reads a spec and :func:`default_policies` gives the paper's set. A user may add a kind of their own
with :func:`register_policy_kind`; nothing registers itself by being imported.

This module sits above the policies and the solvers (``pomdp`` without a file is solved on the fly), so
neither of them imports it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cbm_common import InputError
from cbm_common.deprecation import deprecated
from cbm_pomdp.policies.belief_policy import POMDPPolicy
from cbm_pomdp.policies.heuristics import CBR0, CBR1, CBR2, TBI, TBR, Oracle, RunToFailure
from cbm_pomdp.protocols import Policy
from cbm_pomdp.solvers.pbvi import RenewalPBVI

__all__ = [
    "DEFAULT_POLICY_SPECS",
    "POLICY_KINDS",
    "default_policies",
    "parse_policy_spec",
    "policy_kinds",
    "register_policy_kind",
]

PolicyFactory = Callable[[dict[str, str]], Policy]


def register_policy_kind(kind: str, factory: PolicyFactory) -> None:
    """Make ``kind[:key=value,...]`` parseable; ``factory(params)`` builds and validates the policy.

    ``params`` maps the spec's keys to their raw string values. The factory raises
    :class:`~cbm_common.InputError` with field ``"policy"`` for bad keys or values.
    """
    _REGISTRY[kind.lower()] = factory


def policy_kinds() -> tuple[str, ...]:
    """The registered spec kinds."""
    return tuple(sorted(_REGISTRY))


def _params(spec: str, params: dict[str, str], allowed: dict[str, Callable[[str], Any]]) -> dict[str, Any]:
    out = {}
    for key, raw in params.items():
        if key not in allowed:
            ok = ", ".join(allowed) or "none"
            raise InputError("policy", spec, f"unknown parameter {key!r} (allowed: {ok})")
        try:
            out[key] = allowed[key](raw)
        except ValueError:
            kind = allowed[key].__name__
            raise InputError("policy", spec, f"parameter {key}={raw!r} is not a valid {kind}") from None
    missing = [k for k in allowed if k not in out]
    if missing:
        raise InputError("policy", spec, f"missing parameter {missing[0]}=...")
    return out




def parse_policy_spec(spec: str) -> Policy:
    """Build a policy from a CLI spec ``KIND[:key=value[,key=value...]]``.

    Examples: ``tbr:tau=4``, ``tbi:tau=1``, ``cbr0``, ``cbr1:eta=0.4``, ``cbr2:eta=0.4``, ``rtf``,
    ``oracle`` (and whatever other modules registered). Raises :class:`InputError` naming
    ``--policy`` and the spec for an unknown kind, a bad key, a tau < 1 or an eta outside (0, 1].
    """
    if not isinstance(spec, str) or not spec.strip():
        raise InputError("policy", spec, "empty policy spec")
    text = spec.strip()
    kind, _, rest = text.partition(":")
    kind = kind.strip().lower()
    if kind not in _REGISTRY:
        raise InputError("policy", spec, f"unknown policy kind {kind!r} (known: {', '.join(policy_kinds())})")
    params: dict[str, str] = {}
    if rest.strip():
        for item in rest.split(","):
            key, eq, value = item.partition("=")
            key = key.strip().lower()
            if not eq or not key or not value.strip():
                raise InputError("policy", spec, f"expected key=value, got {item.strip()!r}")
            if key in params:
                raise InputError("policy", spec, f"parameter {key!r} given twice")
            params[key] = value.strip()
    elif ":" in text:
        raise InputError("policy", spec, "expected key=value after ':'")
    try:
        return _REGISTRY[kind](params)
    except InputError as exc:
        if exc.field != "policy":
            raise
        raise InputError("policy", spec, exc.problem) from None  # name the whole spec


#: The policies of ``cbm evaluate`` without ``--policy`` (the paper's Table 3 plus bounds).
DEFAULT_POLICY_SPECS: tuple[str, ...] = (
    "tbr:tau=4", "tbi:tau=1", "cbr0", "cbr1:eta=0.4", "cbr2:eta=0.4", "rtf", "oracle",
)


def default_policies() -> list[Policy]:
    """The default policy set: TBR(4), TBI(1), CBR0, CBR1(0.4), CBR2(0.4), RTF, Oracle."""
    return [parse_policy_spec(s) for s in DEFAULT_POLICY_SPECS]


class _UnsolvedPOMDP:
    """``pomdp`` without a file: solved on the fly on the case it is evaluated on (:meth:`resolve`)."""

    name = "POMDP"

    def __init__(self, rel_gap: float, time_limit: float) -> None:
        self.rel_gap, self.time_limit = rel_gap, time_limit

    def resolve(self, case: Any) -> POMDPPolicy:
        """The policy of the case's belief model (``case.pomdp``: a :class:`~cbm_pomdp.case.MaintenanceCase`)."""
        return RenewalPBVI(rel_gap=self.rel_gap, time_limit=self.time_limit).solve(case.pomdp).policy

    def _unresolved(self, *args: Any) -> Any:
        raise InputError("policy", "pomdp", "resolve(case) the on-the-fly POMDP policy before use")

    initial_info = action = update = _unresolved


def _pomdp_from_spec(params: dict[str, str]) -> Any:
    """Factory of the ``pomdp[:file=PATH][,rel_gap=G][,time_limit=S]`` policy spec (``gap`` = ``rel_gap``)."""
    allowed = {"file", "rel_gap", "gap", "time_limit"}
    bad = sorted(set(params) - allowed)
    if bad:
        raise InputError("policy", f"pomdp:{bad[0]}", "unknown parameter (allowed: file, rel_gap, time_limit)")
    if "file" in params:
        if len(params) > 1:
            raise InputError("policy", "pomdp", "rel_gap/time_limit only apply without file=")
        return POMDPPolicy.load(params["file"])
    if "gap" in params and "rel_gap" in params:
        raise InputError("policy", "pomdp", "give rel_gap (or its old name gap), not both")
    if "gap" in params:
        deprecated("the policy spec parameter pomdp:gap", "pomdp:rel_gap", "0.2.0")
    try:
        gap = float(params.get("rel_gap", params.get("gap", 1e-3)))
        tl = float(params.get("time_limit", 60.0))
    except ValueError:
        raise InputError("policy", "pomdp", "rel_gap and time_limit must be numbers") from None
    if not (gap > 0 and tl > 0):
        raise InputError("policy", "pomdp", "rel_gap and time_limit must be > 0")
    return _UnsolvedPOMDP(gap, tl)


def _kind(spec_kind: str, build: Callable[..., Policy], **allowed: Callable[[str], Any]) -> PolicyFactory:
    """A factory that checks the spec's keys against ``allowed`` (name -> parser) and calls ``build``."""

    def factory(params: dict[str, str]) -> Policy:
        return build(**_params(spec_kind, params, allowed))

    return factory


#: The built-in spec kinds: kind -> factory(params) -> Policy.
POLICY_KINDS: dict[str, PolicyFactory] = {
    "tbr": _kind("tbr", TBR, tau=int),
    "tbi": _kind("tbi", TBI, tau=int),
    "cbr0": _kind("cbr0", CBR0),
    "cbr1": _kind("cbr1", lambda eta: CBR1(eta), eta=float),
    "cbr2": _kind("cbr2", lambda eta: CBR2(eta), eta=float),
    "rtf": _kind("rtf", RunToFailure),
    "oracle": _kind("oracle", Oracle),
    "pomdp": _pomdp_from_spec,
}
_REGISTRY: dict[str, PolicyFactory] = dict(POLICY_KINDS)
