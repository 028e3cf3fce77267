"""The CBM belief policy: alpha vectors (plans) over the belief, run by the belief filter.

A :class:`POMDPPolicy` holds the problem, the observation model and the solver's plans
``(cost_k, length_k, action_k)`` (:mod:`cbm_pomdp.solvers.renewal_bounds`), compared at the solved rate ``g``:
``A_k = cost_k - g * length_k``. In a step it encodes the posterior to a symbol, updates the belief
(:func:`cbm_pomdp.observe.belief.bayes_update`) and takes the action of the plan minimising ``A_k . b``.
Beliefs range over the problem's ``m`` alive states (canonical order, 0 = new). ``info`` is the
decision belief of the previous step: ``e_new`` after a renewal, ``b(s) (1 - detect[s])``
normalised after a clean inspection (``e_new`` under perfect inspection).

It satisfies :class:`~cbm_pomdp.protocols.Policy` and offers the Monte Carlo hook ``mc_kernel``
(:mod:`cbm_pomdp.evaluation.montecarlo`): the bank rows' symbols are computed once, the filter and the decision
run compiled (:mod:`cbm_pomdp.policies._belief_kernels`).

File format (JSON, ``schema_version`` 1; written atomically by :meth:`POMDPPolicy.save`)::

    {"schema_version": 1, "kind": "cbm-pomdp-policy", "name": ..., "rate": g,
     "lower_bound": ..., "upper_bound": ..., "problem": {CBMProblem.to_dict()},
     "observation": {ObservationModel.to_dict()}, "states": [alive state names], "labels": [label names],
     "plans": {"cost": [[m floats], ...], "length": [[...], ...], "action": [int, ...]}}

``states`` and ``labels`` (written since the general model; a file without them, such as an old
paper file, still loads) are checked against the problem and the observation model on loading.
``problem_digest`` (:func:`problem_digest`: SHA-256 of the problem without its step length, written
since this release; an older file without it still loads) ties the plans to the problem they were
solved for: a file whose problem was edited afterwards is refused, and a reader that has the config
(``cbm report --policy-file``, ``cbm explain --config``) compares it with the config's
(:meth:`POMDPPolicy.check_problem`).

Trust no file: :meth:`POMDPPolicy.load` checks before anything uses the plans that the file is no
larger than the memory its parse would need allows (:func:`cbm_common.memory.require_memory`), that it
is JSON nested no deeper than the format (a file of 100,000 ``[`` is one error line, not a crash), and
the invariants of the solver's output: the bounds finite and ordered, ``lower <= rate <= upper`` (and
``rate >= 0``: costs are never negative), every plan's cost and length finite and ``>= 0``, a plan that
continues (``NONE``) lasting at least its first step (``length >= 1``), the transition and observation
rows stochastic (checked by :class:`~cbm_pomdp.model.CBMProblem` and
:class:`~cbm_pomdp.observe.observation.ObservationModel`).

Actions are :class:`~cbm_pomdp.model.Action` values (0 NONE, 1 PM, 2 IN). The CLI's default file is
:data:`DEFAULT_POLICY_PATH` in the working directory.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from cbm_common import InputError, atomic_output
from cbm_common.memory import require_memory
from cbm_pomdp.model import Action, CBMProblem, State
from cbm_pomdp.observe.belief import MaintenancePOMDP, bayes_update, e_new
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies import _belief_kernels as PK
from cbm_pomdp.protocols import MCKernel

__all__ = ["DEFAULT_POLICY_PATH", "SCHEMA_VERSION", "POMDPPolicy", "problem_digest"]

SCHEMA_VERSION = 1
#: Bytes of memory that parsing one byte of a policy file takes at most (Python floats in lists: a
#: 17-digit number of 19 bytes becomes a 24-byte float and an 8-byte list slot, then a numpy copy).
PARSE_BYTES_PER_BYTE = 4.0
#: Most bytes of plan values ``A_k . b`` held at once (:meth:`POMDPPolicy.best_plan`).
BLOCK_BYTES = 32 * 2**20
#: Relative tolerance of the checks ``lower <= rate <= upper`` (the solver's round-off).
RATE_TOL = 1e-9
#: Where ``cbm solve --solver pbvi`` saves the policy when ``--out`` is not given.
DEFAULT_POLICY_PATH = Path("cbm_pomdp_policy.json")


class POMDPPolicy:
    """Alpha-vector policy of the CBM POMDP (see the module docstring).

    Parameters
    ----------
    pomdp:
        The maintenance POMDP (problem and observation model) the plans were computed for.
    cost, length:
        ``(K, m)`` expected cost and number of steps of each plan from a decision belief ``e_s``.
    action:
        ``(K,)`` the first action of each plan (NONE, PM or IN).
    rate:
        The cost rate ``g`` at which plans are compared.
    """

    def __init__(self, pomdp: MaintenancePOMDP, cost: np.ndarray, length: np.ndarray, action: np.ndarray,
                 rate: float, lower: float = math.nan, upper: float = math.nan, name: str = "POMDP") -> None:
        cost = np.ascontiguousarray(cost, dtype=float)
        length = np.ascontiguousarray(length, dtype=float)
        action = np.ascontiguousarray(action, dtype=np.int64)
        m = pomdp.m
        if cost.ndim != 2 or cost.shape[1] != m or cost.shape[0] < 1 or length.shape != cost.shape:
            raise InputError("policy.plans", list(cost.shape),
                             f"cost and length must both be (K, {m}) with K >= 1 (one column per alive state)")
        if action.shape != (cost.shape[0],) or not np.all(np.isin(action, [0, 1, 2])):
            raise InputError("policy.plans.action", action.tolist()[:10], "one action 0/1/2 (NONE/PM/IN) per plan")
        if not (np.all(np.isfinite(cost)) and np.all(np.isfinite(length)) and math.isfinite(rate)):
            raise InputError("policy.plans", "non-finite", "plans and rate must be finite")
        self.pomdp = pomdp
        self.problem, self.obs = pomdp.problem, pomdp.obs
        self.cost, self.length, self.actions = cost, length, action
        self.rate = float(rate)
        self.lower, self.upper = float(lower), float(upper)
        self.A = np.ascontiguousarray(cost - self.rate * length)
        self.name = name

    # ------------------------------------------------------------------ the policy
    def best_plan(self, b: np.ndarray, among: np.ndarray | None = None) -> np.ndarray:
        """``(n,)`` the plan ``k = argmin_k A_k . b`` at each of ``(n, m)`` (or ``(m,)``) decision beliefs
        (``among``: a ``(K,)`` bool mask of the plans allowed; ties to the lower index).

        Computed in blocks of beliefs, so that ``n x K`` values never exceed :data:`BLOCK_BYTES` at once,
        whatever the number of plans."""
        B = np.atleast_2d(np.asarray(b, dtype=float))
        A = self.A if among is None else self.A[among]
        idx = np.arange(len(self.A)) if among is None else np.flatnonzero(among)
        step = max(1, int(BLOCK_BYTES // (8 * max(1, len(A)))))
        out = np.empty(len(B), dtype=np.int64)
        for i in range(0, len(B), step):
            out[i:i + step] = idx[np.argmin(B[i:i + step] @ A.T, axis=1)]
        return out

    def value(self, b: np.ndarray) -> np.ndarray:
        """Upper bound ``min_k A_k . b`` on ``V_g`` at ``(n, m)`` (or ``(m,)``) decision beliefs."""
        B = np.atleast_2d(np.asarray(b, dtype=float))
        return np.einsum("ij,ij->i", B, self.A[self.best_plan(B)])

    def act(self, b: np.ndarray) -> Action:
        """The action at the decision belief ``b``."""
        return Action(int(self.actions[int(self.best_plan(b)[0])]))

    def initial_info(self) -> np.ndarray:
        return e_new(self.pomdp.m)

    def belief_after(self, info: np.ndarray, posterior: np.ndarray) -> np.ndarray:
        """The decision belief after this step's posterior (the step did not fail)."""
        o = int(self.obs.encode(posterior)[0])
        return bayes_update(info, o, self.pomdp.Pa, self.pomdp.Z)[0]

    def action(self, info: np.ndarray, posterior: np.ndarray) -> Action:
        return self.act(self.belief_after(info, posterior))

    def update(self, info: np.ndarray, action: Action, posterior: np.ndarray, revealed: State | None) -> np.ndarray:
        b = self.belief_after(info, posterior)
        if revealed is not None and int(revealed) == 0:  # a clean inspection
            return self.pomdp.inspect(b)[1][0]
        return b

    def mc_kernel(self, probs: np.ndarray):
        """The compiled hook of :mod:`cbm_pomdp.evaluation.montecarlo` (symbols of the evaluator's rows precomputed)."""
        sym = np.ascontiguousarray(self.obs.encode(probs), dtype=np.int64)
        params = (np.ascontiguousarray(self.pomdp.detection, dtype=np.float64), np.ascontiguousarray(self.pomdp.Pa),
                  np.ascontiguousarray(self.pomdp.Z), sym, self.A, self.actions)
        return MCKernel(PK.belief_init, PK.belief_act, PK.belief_update, params, 3 * self.pomdp.m)

    # ------------------------------------------------------------------ persistence
    def check_problem(self, problem: CBMProblem, field: str = "policy", where: str = "") -> None:
        """Refuse ``problem`` unless it is the one the plans were solved for (its :func:`problem_digest`;
        the step length, a label, may differ). ``field`` and ``where`` name the reader's input."""
        if problem_digest(problem) != problem_digest(self.problem):
            raise InputError(field, where or self.name, f"was solved for another problem ({self.problem!r}), not "
                             f"this config's ({problem!r}); solve it for this config or leave the policy file out")

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION, "kind": "cbm-pomdp-policy", "name": self.name, "rate": self.rate,
            "lower_bound": None if not math.isfinite(self.lower) else self.lower,
            "upper_bound": None if not math.isfinite(self.upper) else self.upper,
            "problem_digest": problem_digest(self.problem),
            "problem": self.problem.to_dict(), "observation": self.obs.to_dict(),
            "states": list(self.problem.alive), "labels": list(self.obs.labels),
            "plans": {"cost": self.cost.tolist(), "length": self.length.tolist(), "action": self.actions.tolist()},
        }

    def save(self, path: str | Path) -> Path:
        """Write the policy as JSON (atomically: nothing half-written on failure)."""
        p = Path(path)
        with atomic_output(p, "out") as tmp:
            Path(tmp).write_text(json.dumps(self.to_dict(), indent=1))
        return p

    @classmethod
    def load(cls, path: str | Path, max_memory: float | None = None) -> POMDPPolicy:
        """Read a policy written by :meth:`save`; a bad file raises :class:`InputError` naming it.

        The file is checked before its plans are used (module docstring): its size against
        ``max_memory`` bytes (default :data:`cbm_common.memory.DEFAULT_MAX_MEMORY`), its JSON, its
        digest and the invariants of the plans and bounds."""
        p = Path(path)
        if not p.is_file():
            raise InputError("policy", str(p), "policy file not found")
        try:
            size = p.stat().st_size
        except OSError as exc:
            raise InputError("policy", str(p), f"cannot be read ({exc.strerror})") from None
        require_memory(size * PARSE_BYTES_PER_BYTE, max_memory, "policy", str(p),
                       f"reading this {size / 2**20:.3g} MB policy file")
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except RecursionError:
            raise InputError("policy", str(p), "not a policy file (JSON nested too deeply)") from None
        except (OSError, UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError, an int of 5,000 digits
            raise InputError("policy", str(p), f"not a JSON policy file ({' '.join(str(exc).split())[:160]})") \
                from None
        if not isinstance(d, dict) or d.get("kind") != "cbm-pomdp-policy":
            raise InputError("policy", str(p), "not a cbm-pomdp policy file")
        if d.get("schema_version") != SCHEMA_VERSION:
            raise InputError("policy", str(p), f"schema_version {d.get('schema_version')!r} (expected 1)")
        try:
            plans = d["plans"]
            if not isinstance(plans, dict):
                raise InputError("policy.plans", type(plans).__name__, "must be a table of cost, length and action")
            problem = CBMProblem.from_dict(d["problem"], name=_text(d.get("name", "POMDP")))
            obs = ObservationModel.from_dict(d["observation"])
            for key, have in (("states", list(problem.alive)), ("labels", list(obs.labels))):
                if key in d and (not isinstance(d[key], list) or list(d[key]) != have):
                    raise InputError(f"policy.{key}", d[key], f"do not match the file's model ({', '.join(have)})")
            if "problem_digest" in d and d["problem_digest"] != problem_digest(problem):
                raise InputError("policy.problem_digest", d["problem_digest"], "does not match the file's problem "
                                 "(its problem was changed after the policy was solved for it)")
            cost, length = _plan_array(plans, "cost"), _plan_array(plans, "length")
            action = plans["action"]
            if not isinstance(action, list) or not all(type(a) is int and a in (0, 1, 2) for a in action):
                raise InputError("policy.plans.action", action, "must be a list of actions 0/1/2 (NONE/PM/IN)")
            action = np.asarray(action, dtype=np.int64)
            rate, lower, upper = _number(d, "rate"), _bound(d, "lower_bound"), _bound(d, "upper_bound")
            pol = cls(MaintenancePOMDP(problem, obs), cost, length, action, rate, lower, upper,
                      name=_text(d.get("name", "POMDP")))
            pol._check_invariants()
            return pol
        except InputError as exc:
            value = " ".join(repr(exc.value).split())
            value = value if len(value) <= 60 else value[:57] + "..."
            raise InputError("policy", str(p), f"{exc.field} = {value}: {exc.problem}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError("policy", str(p), f"malformed policy file ({type(exc).__name__}: {exc})") from None

    def _check_invariants(self) -> None:
        """What every solved policy satisfies (module docstring); :class:`InputError` naming the entry."""
        lo, hi, g = self.lower, self.upper, self.rate
        tol = RATE_TOL * max(1.0, abs(g))
        if g < -tol:
            raise InputError("policy.rate", g, "must be >= 0 (a cost per step; costs are never negative)")
        if math.isfinite(lo) and math.isfinite(hi) and lo > hi + tol:
            raise InputError("policy.lower_bound", [lo, hi], "must not exceed upper_bound")
        if math.isfinite(lo) and g < lo - tol:
            raise InputError("policy.rate", g, f"must lie within the bounds (>= lower_bound {lo:.10g})")
        if math.isfinite(hi) and g > hi + tol:
            raise InputError("policy.rate", g, f"must lie within the bounds (<= upper_bound {hi:.10g})")
        for key, arr in (("cost", self.cost), ("length", self.length)):
            bad = np.argwhere(arr < 0)
            if len(bad):
                k, j = (int(x) for x in bad[0])
                raise InputError(f"policy.plans.{key}[{k}]", arr[k].tolist(), "must be >= 0")
        cont = self.actions == int(Action.NONE)
        short = np.argwhere(cont[:, None] & (self.length < 1.0 - 1e-9))
        if len(short):
            k = int(short[0][0])
            raise InputError(f"policy.plans.length[{k}]", self.length[k].tolist(), "a plan that continues (action "
                             "0, NONE) lasts at least its first step: lengths must be >= 1")

    def __repr__(self) -> str:
        return f"POMDPPolicy(name={self.name!r}, plans={len(self.actions)}, rate={self.rate:.6g})"


def problem_digest(problem: CBMProblem) -> str:
    """SHA-256 (hex) of what a policy's optimality depends on: the problem's tables without its step
    length (a label for reports), as canonical JSON."""
    d = problem.to_dict()
    d["model"] = {k: v for k, v in d["model"].items() if k != "step"}
    text = json.dumps(d, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _text(v: Any) -> str:
    if not isinstance(v, str):
        raise InputError("policy.name", v, "must be text")
    return v


def _number(d: dict[str, Any], key: str) -> float:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise InputError(f"policy.{key}", v, "must be a finite number")
    return float(v)


def _bound(d: dict[str, Any], key: str) -> float:
    """A bound: ``null`` (none known) or a finite number."""
    return math.nan if d.get(key) is None else _number(d, key)


def _plan_array(plans: dict[str, Any], key: str) -> np.ndarray:
    """``(K, m)`` plans: a list of lists of plain numbers (no text, no booleans, nothing nested deeper)."""
    rows = plans[key]
    if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
        raise InputError(f"policy.plans.{key}", type(rows).__name__, "must be a list of rows of numbers")
    for k, r in enumerate(rows):
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in r):
            raise InputError(f"policy.plans.{key}[{k}]", r, "must be numbers")
    return np.asarray(rows, dtype=float)
