"""Cassandra's ``.POMDP`` format (read and write) and pomdp-solve's ``.alpha`` format.

Reader (:func:`read_pomdp`, :func:`parse_pomdp`): the whole grammar of pomdp-solve's ``parser.y``
(summary in ``docs/pomdp-solver.md``, section "The .POMDP format"):

* preamble in any order: ``discount:``, ``values: reward|cost``, ``states:``, ``actions:``,
  ``observations:`` as a count or a list of names (elements are then referred to by name or number);
* ``start:`` as |S| probabilities, ``uniform``, one state (name, or number when S > 1);
  ``start include:`` / ``start exclude:`` lists (uniform over the listed / the other states);
  no start line means uniform;
* ``T:``, ``O:``, ``R:`` entries with ``*`` wildcards in every position, in the single-value, row
  and matrix forms, and the keywords ``identity`` (T matrices), ``uniform`` (T/O rows and matrices)
  and ``reset`` (a T row equal to the start belief); later entries override earlier ones;
* ``#`` comments; tokens separated by any whitespace (newlines carry no meaning);
* files without ``observations:`` are MDPs (one dummy observation; ``R: a : s : s' v``,
  ``R: a : s <row over s'>`` and ``R: a <S x S matrix>``).

Rewards are folded as pomdp-solve does: ``R(a, s) = sum_{s', o} T(s'|s,a) Z(o|s',a) R(a, s, s', o)``,
where ``R(a, s, s', o)`` is the value of the *last* entry that matches. Rows of T, Z and the start
vector must sum to 1 within pomdp-solve's EPSILON = 1e-5 (the files carry 6-decimal rounding) and
are then renormalised. Errors raise :class:`PomdpFormatError` with ``file:line:column``; row-sum
errors name the row. PomdpX (``.pomdpx``, XML) is not supported.

Writer (:func:`write_pomdp`, :func:`format_pomdp`): names (when they are valid identifiers) or
counts, the start vector, ``T: a : s : s' p`` and ``O: a : s' : o p`` for every non-zero entry, and
the **reduced** rewards as ``R: a : s : * : * v``. Reading the output gives back the same
:class:`~cbm_pomdp.finite.model.FinitePOMDP` (same names and sizes; arrays equal to ~1e-15, the reader's
row renormalisation being the only change), though not the original file's R(a, s, s', o) detail.

``.alpha`` (:func:`read_alpha`, :func:`write_alpha`): per vector, a line with the action index, a
line with |S| values, a blank line.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from cbm_common import InputError, atomic_output
from cbm_common.memory import require_memory
from cbm_pomdp.finite.model import FinitePOMDP

__all__ = [
    "PomdpFormatError",
    "format_pomdp",
    "parse_pomdp",
    "read_alpha",
    "read_pomdp",
    "write_alpha",
    "write_pomdp",
]

EPSILON = 1e-5
_RESERVED = frozenset("discount values states actions observations T O R uniform identity reward cost start include "
                      "exclude reset".split())
_PREAMBLE = ("discount", "values", "states", "actions", "observations")
_TOKEN = re.compile(r"#[^\n]*|[0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?|[A-Za-z][A-Za-z0-9_\-]*|[:*+\-]|\S")
_NUMBER = re.compile(r"[0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?\Z")
_INT = re.compile(r"[0-9]+\Z")
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*\Z")


class PomdpFormatError(InputError):
    """A malformed ``.POMDP`` or ``.alpha`` file; the message is ``file:line:col: problem``."""

    def __init__(self, source: str, problem: str, line: int | None = None, col: int | None = None,
                 token: str | None = None) -> None:
        where = f"{source}:{line}:{col}" if line is not None else str(source)
        self.source, self.line, self.col, self.token = source, line, col, token
        self.field, self.value, self.problem = where, token, problem
        ValueError.__init__(self, f"{where}: {problem}")


class _Parser:
    def __init__(self, text: str, source: str, discount: float | None = None,
                 max_memory: float | None = None) -> None:
        self.text, self.source = text, source
        self.default_discount = discount
        self.max_memory = max_memory
        self.toks = [t for t in _TOKEN.findall(text) if t[0] != "#"]
        self.i, self.n = 0, len(self.toks)

    def offset(self, i: int) -> int:
        """Character offset of token ``i`` (recomputed only when an error is reported)."""
        k = 0
        for m in _TOKEN.finditer(self.text):
            if m.group()[0] != "#":
                if k == i:
                    return m.start()
                k += 1
        return len(self.text)

    # --- tokens ------------------------------------------------------------------------------
    def error(self, problem: str, i: int | None = None) -> PomdpFormatError:
        i = self.i if i is None else i
        if i >= self.n:
            off, tok = len(self.text), None
            problem = problem.replace("got ", "got end of file", 1) if "got " in problem else problem
        else:
            off, tok = self.offset(i), self.toks[i]
        line = self.text.count("\n", 0, off) + 1
        col = off - (self.text.rfind("\n", 0, off) + 1) + 1
        return PomdpFormatError(self.source, problem, line, col, tok)

    def peek(self, k: int = 0) -> str | None:
        j = self.i + k
        return self.toks[j] if j < self.n else None

    def got(self) -> str:
        t = self.peek()
        return "got " if t is None else f"got {t!r}"

    def expect(self, tok: str) -> None:
        if self.peek() != tok:
            raise self.error(f"expected {tok!r}, {self.got()}")
        self.i += 1

    def number(self, what: str = "a number", prob: bool = False) -> float:
        t = self.peek()
        sign = 1.0
        if t in ("-", "+") and not prob:
            sign = -1.0 if t == "-" else 1.0
            self.i += 1
            t = self.peek()
        if t is None or not _NUMBER.match(t):
            raise self.error(f"expected {what}, {self.got()}")
        v = sign * float(t)
        if prob and v > 1.0:
            raise self.error(f"expected {what}, {self.got()} (larger than 1)")
        self.i += 1
        return v

    def numbers(self, k: int, what: str, prob: bool) -> np.ndarray:
        out = np.empty(k)
        for j in range(k):
            out[j] = self.number(what, prob)
        return out

    # --- preamble ----------------------------------------------------------------------------
    def names(self, what: str) -> tuple[int, list[str] | None]:
        self.expect(":")
        t = self.peek()
        if t is not None and _INT.match(t):
            self.i += 1
            n = int(t)
            if n < 1:
                raise self.error(f"{what}: need at least 1", self.i - 1)
            return n, None
        names = []
        while (t := self.peek()) is not None and _IDENT.match(t) and t not in _RESERVED:
            names.append(t)
            self.i += 1
        if not names:
            raise self.error(f"expected a count or a list of {what} names, {self.got()}")
        if len(set(names)) != len(names):
            raise self.error(f"duplicate {what} name {next(x for x in names if names.count(x) > 1)!r}")
        return len(names), names

    def parse(self) -> FinitePOMDP:
        head: dict = {}
        while (t := self.peek()) in _PREAMBLE:
            at = self.i
            self.i += 1
            if t in head:
                raise self.error(f"{t!r} given twice", at)
            if t == "discount":
                self.expect(":")
                head[t] = self.number("a discount factor in [0, 1]")
                if not 0.0 <= head[t] <= 1.0:
                    raise self.error(f"discount must lie in [0, 1], got {head[t]!r}", self.i - 1)
            elif t == "values":
                self.expect(":")
                word = self.peek()
                if self.default_discount is not None and word in ("rewards", "costs"):
                    word = word[:-1]  # lenient mode (a discount was supplied): pomdp-solve's old plural forms
                if word not in ("reward", "cost"):
                    hint = " (old plural form: supply a discount to read it leniently)" if word in (
                        "rewards", "costs") else ""
                    raise self.error(f"expected 'reward' or 'cost', {self.got()}{hint}")
                head[t] = word
                self.i += 1
            else:
                head[t] = self.names(t)
        if "discount" not in head and self.default_discount is not None:
            head["discount"] = float(self.default_discount)
        for req in ("discount", "values", "states", "actions"):
            if req not in head:
                raise self.error(f"missing '{req}:' line in the preamble (before {self.got()})")
        self.mdp = "observations" not in head
        S, self.snames = head["states"]
        A, self.anames = head["actions"]
        O, self.onames = head.get("observations", (1, None))
        self.S, self.A, self.O = S, A, O
        # dense T (A, S, S), Z (A, S, O) and the name lookups: refused before anything is allocated
        require_memory(8.0 * A * S * (S + O + 1) + 200.0 * (S + A + O), self.max_memory, "pomdp",
                       f"{self.source} (states: {S}, actions: {A}, observations: {O})", "the dense model")
        self.lookup = {kind: (n, {**{str(i): i for i in range(n)}, **{v: i for i, v in enumerate(nm or ())}})
                       for kind, n, nm in (("state", S, self.snames), ("action", A, self.anames),
                                           ("observation", O, self.onames))}
        self.start = self.parse_start()
        self.T = np.zeros((A, S, S))
        self.Z = np.zeros((A, S, O))
        if self.mdp:
            self.Z[:] = 1.0
        self.rewards: list = []
        while (t := self.peek()) is not None:
            if t == "T":
                self.entry_T()
            elif t == "O":
                if self.mdp:
                    raise self.error("O: entries need an 'observations:' line (without it the file is an MDP)")
                self.entry_O()
            elif t == "R":
                self.entry_R()
            elif t in _PREAMBLE or t == "start":
                raise self.error(f"{t!r} must come before the T:, O: and R: entries")
            else:
                raise self.error(f"expected a T:, O: or R: entry, {self.got()}")
        return self.build(head)

    def ref(self, kind: str) -> int | None:
        """An element reference: name, number or '*' (None)."""
        n, names = self.lookup[kind]
        t = self.peek()
        if t == "*":
            self.i += 1
            return None
        j = names.get(t)
        if j is not None:
            self.i += 1
            return j
        if t is not None and _INT.match(t):
            raise self.error(f"{kind} number {t} out of range 0..{n - 1}")
        if t is not None and _IDENT.match(t) and t not in _RESERVED:
            raise self.error(f"unknown {kind} {t!r}")
        raise self.error(f"expected {'an' if kind[0] in 'ao' else 'a'} {kind} (name, number or '*'), {self.got()}")

    def parse_start(self) -> np.ndarray:
        S = self.S
        if self.peek() != "start":
            return np.full(S, 1.0 / S)
        self.i += 1
        kw = self.peek()
        if kw in ("include", "exclude"):
            self.i += 1
            self.expect(":")
            mask = np.zeros(S, dtype=bool)
            first = True
            while first or (self.peek() not in (None, "T", "O", "R") and self.peek() not in _RESERVED):
                j = self.ref("state")
                mask[slice(None) if j is None else j] = True
                first = False
            if kw == "exclude":
                mask = ~mask
            if not mask.any():
                raise self.error("'start exclude:' leaves no state", self.i - 1)
            return mask / mask.sum()
        self.expect(":")
        t = self.peek()
        if t == "uniform":
            self.i += 1
            return np.full(S, 1.0 / S)
        if t is not None and _IDENT.match(t) and t not in _RESERVED:
            j = self.ref("state")
            b = np.zeros(S)
            b[j] = 1.0
            return b
        at = self.i
        if t is not None and _INT.match(t) and S > 1 and not (self.peek(1) and _NUMBER.match(self.peek(1))):
            j = self.ref("state")
            b = np.zeros(S)
            b[j] = 1.0
            return b
        b = self.numbers(S, "a start probability", prob=True)
        if abs(b.sum() - 1.0) > EPSILON:
            raise self.error(f"start probabilities sum to {b.sum():.9g}, expected 1", at)
        return b / b.sum()

    # --- entries -----------------------------------------------------------------------------
    def specs(self, kinds: tuple[str, ...]) -> list:
        """``X : r1 [: r2 [: ...]]``: the references given (at least one, at most len(kinds))."""
        self.i += 1
        self.expect(":")
        out = [self.ref(kinds[0])]
        while len(out) < len(kinds) and self.peek() == ":":
            self.i += 1
            out.append(self.ref(kinds[len(out)]))
        return out

    @staticmethod
    def _ix(refs) -> tuple:
        return tuple(slice(None) if r is None else r for r in refs)

    def entry_T(self) -> None:
        refs = self.specs(("action", "state", "state"))
        S, ix = self.S, self._ix(refs)
        t = self.peek()
        if len(refs) == 3:
            self.T[ix] = self.number("a probability", prob=True)
        elif len(refs) == 2:
            if t in ("uniform", "reset"):
                self.i += 1
                self.T[ix] = 1.0 / S if t == "uniform" else self.start
            else:
                self.T[ix] = self.numbers(S, "a probability", prob=True)
        else:
            if t in ("uniform", "identity"):
                self.i += 1
                self.T[ix] = 1.0 / S if t == "uniform" else np.eye(S)
            elif t == "reset":
                raise self.error("'reset' is a row keyword (T: a : s reset), not a matrix one")
            else:
                self.T[ix] = self.numbers(S * S, "a probability", prob=True).reshape(S, S)

    def entry_O(self) -> None:
        refs = self.specs(("action", "state", "observation"))
        O, ix = self.O, self._ix(refs)
        t = self.peek()
        if len(refs) == 3:
            self.Z[ix] = self.number("a probability", prob=True)
        elif t == "identity":
            raise self.error("'identity' is not allowed for O (only for T matrices)")
        elif t == "reset":
            raise self.error("'reset' is allowed only in T rows")
        elif t == "uniform":
            self.i += 1
            self.Z[ix] = 1.0 / O
        elif len(refs) == 2:
            self.Z[ix] = self.numbers(O, "a probability", prob=True)
        else:
            self.Z[ix] = self.numbers(self.S * O, "a probability", prob=True).reshape(self.S, O)

    def entry_R(self) -> None:
        S, O = self.S, self.O
        start = self.i
        if self.mdp:
            refs = self.specs(("action", "state", "state"))
            if len(refs) == 3:
                self.rewards.append((*refs, None, self.number("a reward")))
            elif len(refs) == 2:
                self.rewards.append((*refs, None, None, self.numbers(S, "a reward", False)[:, None]))
            else:
                M = self.numbers(S * S, "a reward", False).reshape(S, S)
                for s in range(S):
                    self.rewards.append((refs[0], s, None, None, M[s][:, None]))
            return
        refs = self.specs(("action", "state", "state", "observation"))
        if len(refs) == 1:
            raise self.error("'R: a <matrix>' is allowed only in MDP files (without 'observations:'); "
                             "use 'R: a : s <matrix>'", start)
        if len(refs) == 4:
            self.rewards.append((*refs, self.number("a reward")))
        elif len(refs) == 3:
            self.rewards.append((*refs, None, self.numbers(O, "a reward", False)[None, :]))
        else:
            self.rewards.append((*refs, None, None, self.numbers(S * O, "a reward", False).reshape(S, O)))

    # --- semantics ---------------------------------------------------------------------------
    def check_rows(self, X: np.ndarray, name: str, row: str) -> np.ndarray:
        sums = X.sum(axis=2)
        bad = np.argwhere(np.abs(sums - 1.0) > EPSILON)
        if bad.size:
            a, s = bad[0]
            an = self.anames[a] if self.anames else str(a)
            sn = self.snames[s] if self.snames else str(s)
            raise PomdpFormatError(self.source, f"{name}[a={an}][{row}={sn}]: row sums to {sums[a, s]:.9g}, "
                                                f"expected 1 (tolerance {EPSILON:g})")
        return X / sums[..., None]

    def build(self, head: dict) -> FinitePOMDP:
        T = self.check_rows(self.T, "T", "s")
        Z = self.check_rows(self.Z, "O", "s'")
        R = _fold_rewards(self.rewards, T, Z)
        return FinitePOMDP(T, Z, R, head["discount"], self.start, states=self.snames or (),
                           actions=self.anames or (), observations=self.onames or (), values=head["values"])


def _fold_rewards(entries: list, T: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """``R[a, s] = sum_{s', o} T Z R(a, s, s', o)`` with "last matching entry wins" (see module docstring).

    Each entry is ``(a, s, s', o, value)``; ``None`` is a wildcard; ``value`` is a scalar or an array that
    broadcasts onto the covered ``(s', o)`` block. Per (a, s), the last entry covering every (s', o)
    is the base; later partial entries are applied on a dense (S, O) block only where they exist.
    """
    A, S, O = Z.shape
    base = np.full((A, S), -1, dtype=np.int64)
    partial: dict[tuple[int, int], list[int]] = {}
    for e, (a, s, s2, o, _v) in enumerate(entries):
        aa = range(A) if a is None else (a,)
        ss = range(S) if s is None else (s,)
        if s2 is None and o is None:
            base[(slice(None) if a is None else a), (slice(None) if s is None else s)] = e
            if partial:
                for key in [k for k in partial if (a is None or k[0] == a) and (s is None or k[1] == s)]:
                    del partial[key]
        else:
            for ai in aa:
                for si in ss:
                    partial.setdefault((ai, si), []).append(e)
    R = np.zeros((A, S))
    scalar = np.array([np.ndim(v) == 0 for *_, v in entries] + [True])
    sval = np.array([float(v) if np.ndim(v) == 0 else np.nan for *_, v in entries] + [0.0])
    is_scalar = scalar[base]
    R[is_scalar] = sval[base[is_scalar]]          # sum_{s', o} T Z = 1: the fold of a constant is itself
    for e in np.unique(base[~is_scalar]):
        M = np.broadcast_to(entries[e][4], (S, O))
        for a in np.unique(np.nonzero(base == e)[0]):
            rows = np.flatnonzero(base[a] == e)
            R[a, rows] = T[a, rows] @ (Z[a] * M).sum(axis=1)
    for (a, s), ids in partial.items():
        e0 = base[a, s]
        D = np.zeros((S, O)) if e0 < 0 else np.array(np.broadcast_to(entries[e0][4], (S, O)), dtype=np.float64)
        for e in ids:
            _, _, s2, o, v = entries[e]
            ix = (slice(None) if s2 is None else slice(s2, s2 + 1), slice(None) if o is None else slice(o, o + 1))
            D[ix] = v
        R[a, s] = T[a, s] @ (Z[a] * D).sum(axis=1)
    return R


def parse_pomdp(text: str, source: str = "<string>", discount: float | None = None,
                max_memory: float | None = None) -> FinitePOMDP:
    """Parse the text of a ``.POMDP`` file; ``source`` names it in error messages.

    ``discount`` supplies the discount factor of a file that has no ``discount:`` line (a line in the
    file wins). Giving it also accepts the non-conforming plural ``values: rewards|costs`` of some
    old pomdp-solve examples (ejs4-ejs7). Without it the grammar is strict. ``max_memory`` (bytes;
    default :data:`cbm_common.memory.DEFAULT_MAX_MEMORY`) caps the dense model that the declared
    ``states:``/``actions:``/``observations:`` imply: a larger one is refused before allocating.
    """
    if discount is not None and not 0.0 <= float(discount) <= 1.0:
        raise InputError("discount", discount, "must lie in [0, 1]")
    return _Parser(text, source, discount, max_memory).parse()


def read_pomdp(path: str | os.PathLike, discount: float | None = None, max_memory: float | None = None) -> FinitePOMDP:
    """Read a ``.POMDP`` file (see the module docstring); errors name ``file:line:col``.

    ``discount``, ``max_memory``: as in :func:`parse_pomdp`.
    """
    p = Path(path)
    if p.suffix.lower() == ".pomdpx":
        raise PomdpFormatError(p.name, "PomdpX (.pomdpx, XML) files are not supported; use the Cassandra .pomdp form")
    if not p.is_file():
        raise InputError("pomdp", str(p), "file not found")
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        raise PomdpFormatError(p.name, f"not a text file ({exc.reason})") from None
    return parse_pomdp(text, p.name, discount, max_memory)


# ---------------------------------------------------------------------------------------- writer
def _num(x: float) -> str:
    return repr(float(x))


def _header_names(names: tuple[str, ...]) -> str:
    ok = all(_IDENT.match(n) and n not in _RESERVED for n in names)
    default = names == tuple(str(i) for i in range(len(names)))
    return " ".join(names) if ok and not default else str(len(names))


def format_pomdp(model: FinitePOMDP) -> str:
    """The text of a ``.POMDP`` file for ``model`` (rewards in the reduced form ``R: a : s : * : * v``)."""
    lines = [
        "# written by cbm_pomdp.finite.pomdp_io; rewards are the expected immediate values R(a, s)",
        f"discount: {_num(model.discount)}",
        f"values: {model.values}",
        f"states: {_header_names(model.states)}",
        f"actions: {_header_names(model.actions)}",
        f"observations: {_header_names(model.observations)}",
        "start: " + " ".join(_num(v) for v in model.start),
        "",
    ]
    for a, s, s2 in zip(*np.nonzero(model.T), strict=True):
        lines.append(f"T: {a} : {s} : {s2} {_num(model.T[a, s, s2])}")
    for a, s2, o in zip(*np.nonzero(model.Z), strict=True):
        lines.append(f"O: {a} : {s2} : {o} {_num(model.Z[a, s2, o])}")
    for a, s in zip(*np.nonzero(model.R), strict=True):
        lines.append(f"R: {a} : {s} : * : * {_num(model.R[a, s])}")
    return "\n".join(lines) + "\n"


def write_pomdp(model: FinitePOMDP, path: str | os.PathLike) -> None:
    """Write ``model`` as a ``.POMDP`` file (atomically); it reads back to the same model."""
    text = format_pomdp(model)
    with atomic_output(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


# ---------------------------------------------------------------------------------------- .alpha
def write_alpha(path: str | os.PathLike, alphas: np.ndarray, actions: np.ndarray) -> None:
    """Write alpha vectors ``(K, S)`` and their actions ``(K,)`` in pomdp-solve's ``.alpha`` format."""
    alphas = np.asarray(alphas, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.int64)
    if alphas.ndim != 2 or actions.shape != (alphas.shape[0],):
        raise InputError("alphas", alphas.shape, "need (K, S) vectors and K actions")
    text = "".join(f"{int(a)}\n{' '.join(_num(v) for v in row)}\n\n" for a, row in zip(actions, alphas, strict=True))
    with atomic_output(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


def read_alpha(path: str | os.PathLike, n_states: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read a ``.alpha`` file; returns ``(alphas (K, S), actions (K,))``.

    Without ``n_states`` each vector is the line after its action line; with it, values may wrap
    over several lines. Errors name ``file:line:col``.
    """
    p = Path(path)
    text = p.read_text(encoding="utf-8")
    toks = [(m.group(), m.start()) for m in re.finditer(r"\S+", text)]
    line_of = [text.count("\n", 0, off) + 1 for _, off in toks]

    def err(j: int, problem: str) -> PomdpFormatError:
        if j >= len(toks):
            return PomdpFormatError(p.name, problem.replace("got ", "got end of file", 1))
        off = toks[j][1]
        return PomdpFormatError(p.name, problem, line_of[j], off - (text.rfind("\n", 0, off) + 1) + 1, toks[j][0])

    alphas, actions, j = [], [], 0
    while j < len(toks):
        t = toks[j][0]
        if not _INT.match(t):
            raise err(j, f"expected an action index (integer), got {t!r}")
        actions.append(int(t))
        j += 1
        if n_states is None:
            ln = line_of[j] if j < len(toks) else None
            k = j
            while k < len(toks) and line_of[k] == ln:
                k += 1
        else:
            k = j + n_states
        vals = []
        for q in range(j, k):
            if q >= len(toks):
                raise err(q, "expected an alpha-vector value, got ")
            try:
                vals.append(float(toks[q][0]))
            except ValueError:
                raise err(q, f"expected an alpha-vector value, got {toks[q][0]!r}") from None
        if not vals:
            raise err(j, "expected an alpha-vector line, got ")
        if alphas and len(vals) != len(alphas[0]):
            raise err(j, f"vector has {len(vals)} values, the first had {len(alphas[0])}")
        alphas.append(vals)
        j = k
    if not alphas:
        raise PomdpFormatError(p.name, "no alpha vectors in the file")
    return np.array(alphas), np.array(actions, dtype=np.int64)
