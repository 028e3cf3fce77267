"""The .POMDP reader/writer and the .alpha format: every benchmark file, each grammar form, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.finite.pomdp_io import (
    PomdpFormatError,
    format_pomdp,
    parse_pomdp,
    read_alpha,
    read_pomdp,
    write_alpha,
    write_pomdp,
)

#: Files that do not conform to the grammar (no discount line, ``values: rewards``): SOURCES.md says so.
NONCONFORMING = {"ejs4.POMDP", "ejs5.POMDP", "ejs6.POMDP", "ejs7.POMDP"}
#: |S|, |A|, |O| and discount from SOURCES.md (an independent transcription of each preamble).
SIZES = {"TagAvoid.pomdp": (870, 5, 30, 0.95), "RockSample_5_5.pomdp": (801, 10, 2, 0.95),
         "aloha.30.POMDP": (90, 29, 3, 0.999), "hallway.POMDP": (60, 5, 21, 0.95),
         "bridge-repair.POMDP": (5, 12, 5, 1.0), "mini-hall2.POMDP": (13, 3, 9, 0.95)}

HEAD = "discount: 0.9\nvalues: reward\nstates: 3\nactions: 2\nobservations: 2\n"


def model(text: str) -> FinitePOMDP:
    return parse_pomdp(text, "t.pomdp")


@pytest.mark.slow
@pytest.mark.pomdp_files("*")  # every .pomdp file in tests/data/pomdp and ../shared
def test_benchmark_file_parses_and_round_trips(pomdp_file, pomdp_name):
    name, path = pomdp_name, pomdp_file(pomdp_name)
    if name in NONCONFORMING:
        with pytest.raises(PomdpFormatError, match=r"ejs\d\.POMDP:3:9: expected 'reward' or 'cost', got 'rewards'"):
            read_pomdp(path)
        if name == "ejs7.POMDP":  # its O : 1 row [0.4 0.7] sums to 1.1: invalid whatever the discount
            with pytest.raises(PomdpFormatError, match=r"O\[a=1\]\[s'=1\]: row sums to 1.1"):
                read_pomdp(path, discount=0.95)
            return
        m = read_pomdp(path, discount=0.95)  # SOURCES.md: "or supply a discount"
        assert m.discount == 0.95 and m.values == "reward"
    else:
        m = read_pomdp(path)
    if name in SIZES:
        assert (m.n_states, m.n_actions, m.n_obs, m.discount) == SIZES[name]
    back = parse_pomdp(format_pomdp(m))
    assert back.allclose(m, atol=1e-14)
    assert back.states == m.states and back.values == m.values


def test_tiger_arrays(benchmarks_dir, shared_pomdp_file):
    """tests/data's Tiger (written from the published definition) against the definition and the copies."""
    m = read_pomdp(benchmarks_dir / "tiger.95.POMDP")
    np.testing.assert_array_equal(m.T[0], np.eye(2))
    np.testing.assert_array_equal(m.T[1], np.full((2, 2), 0.5))
    np.testing.assert_array_equal(m.Z[0], [[0.85, 0.15], [0.15, 0.85]])
    np.testing.assert_array_equal(m.R, [[-1, -1], [-100, 10], [10, -100]])
    assert m.actions == ("listen", "open-left", "open-right") and m.states == ("tiger-left", "tiger-right")
    for other in ("Tiger.pomdp", "tiger.95.POMDP"):  # SARSOP's (GPL) and pomdp-solve's copies, in ../shared only
        path = shared_pomdp_file(other)
        if path is not None:                          # same model (SARSOP's has other observation names)
            copy = read_pomdp(path)
            np.testing.assert_array_equal(copy.T, m.T)
            np.testing.assert_array_equal(copy.R, m.R)


def test_hallway_reward_on_next_state_is_folded(benchmarks_dir):
    """R: * : * : 56 : * 1 gives R(a, s) = P(s' = goal | s, a), summed over the four goal states."""
    m = read_pomdp(benchmarks_dir / "hallway.POMDP")
    np.testing.assert_allclose(m.R, m.T[:, :, 56:60].sum(axis=2), atol=1e-12)


# ------------------------------------------------------------------------------------ grammar forms
def test_names_matrix_identity_uniform_and_wildcards():
    m = model("""# comment
    values: cost
    discount : 0.5   # colon after a space
    states: a b c actions: go stay
    observations: lo hi
    start: uniform
    T: stay identity
    T: go uniform
    T: go : c
       0 0 1                                 # row form overrides
    T: go : a : b 0.2  T:go:a:a 0.8 T: go : a : c 0
    O: * uniform
    O: stay : * : lo 1   O: stay : * : hi 0
    R: * : * : * : * -1
    R: go : a : * : * 5
    """)
    assert m.values == "cost" and m.discount == 0.5 and m.states == ("a", "b", "c")
    np.testing.assert_array_equal(m.T[1], np.eye(3))
    np.testing.assert_allclose(m.T[0], [[0.8, 0.2, 0], [1 / 3, 1 / 3, 1 / 3], [0, 0, 1]])
    np.testing.assert_array_equal(m.Z[0], np.full((3, 2), 0.5))
    np.testing.assert_array_equal(m.Z[1], [[1, 0]] * 3)
    np.testing.assert_array_equal(m.R, [[5, -1, -1], [-1, -1, -1]])
    np.testing.assert_allclose(m.start, np.full(3, 1 / 3))


def test_reward_fold_with_overrides():
    """R(a,s) = sum_{s',o} T Z R(a,s,s',o), the last matching entry winning (pomdp-solve's rule)."""
    m = model(HEAD + """
    T: * : * 0.5 0.25 0.25
    O: 0 : * 0.4 0.6
    O: 1 uniform
    R: * : * : * : * 1
    R: 0 : 0 : 1 : *  10
    R: 0 : 0 : 1 : 1  20
    R: 0 : 1 : 2      3 4
    R: 1 : 2
      1 2
      3 4
      5 6
    R: 1 : 2 : * : * 7
    """)
    r00 = 0.5 * 1 + 0.25 * (10 * 0.4 + 20 * 0.6) + 0.25 * 1
    r01 = 0.5 * 1 + 0.25 * 1 + 0.25 * (3 * 0.4 + 4 * 0.6)
    np.testing.assert_allclose(m.R, [[r00, r01, 1], [1, 1, 7]])
    m2 = model(HEAD + "T: * : * 0.5 0.25 0.25\nO: * uniform\nR: 1 : 2\n1 2\n3 4\n5 6\n")
    assert m2.R[1, 2] == pytest.approx(0.5 * 1.5 + 0.25 * 3.5 + 0.25 * 5.5)
    assert (m2.R[0] == 0).all()


def test_reset_row_and_start_forms():
    body = "T: * identity\nT: 1 : 2 reset\nO: * uniform\n"
    head = "discount: 0.9\nvalues: reward\nstates: x y z\nactions: 2\nobservations: 2\n"
    cases = {
        "start: 0.2 0.3 0.5": [0.2, 0.3, 0.5],
        "start: 0 1 0": [0, 1, 0],
        "start: z": [0, 0, 1],
        "start: 1": [0, 1, 0],
        "start include: x z": [0.5, 0, 0.5],
        "start exclude: y": [0.5, 0, 0.5],
        "start exclude: 0 1": [0, 0, 1],
        "": [1 / 3] * 3,
    }
    for line, want in cases.items():
        m = model(head + line + "\n" + body)
        np.testing.assert_allclose(m.start, want, err_msg=line)
        np.testing.assert_allclose(m.T[1, 2], want, err_msg=line)


def test_start_tolerance_and_renormalisation():
    m = model(HEAD + "start: 0.333333 0.333333 0.333336\nT: * identity\nO: * uniform\n")
    assert m.start.sum() == pytest.approx(1.0, abs=1e-15)
    with pytest.raises(PomdpFormatError, match=r"t.pomdp:6:8: start probabilities sum to 0.9"):
        model(HEAD + "start: 0.3 0.3 0.3\nT: * identity\nO: * uniform\n")


def test_mdp_file_without_observations():
    m = model("discount: 0.9\nvalues: reward\nstates: 2\nactions: 2\n"
              "T: 0 identity\nT: 1 uniform\nR: 0 : 0 : 1 4\nR: 1 : 1 2 6\nR: 1\n1 2\n3 4\n")
    assert m.n_obs == 1
    np.testing.assert_allclose(m.R, [[0, 0], [1.5, 3.5]])
    m = model("discount: 0.9\nvalues: reward\nstates: 2\nactions: 1\nT: 0 uniform\nR: 0 : * 2 6\n")
    np.testing.assert_allclose(m.R, [[4, 4]])


# ------------------------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    ("text", "match"),
    [
        (HEAD + "T: 0 : 0 : 1 x", r"t.pomdp:6:14: expected a probability, got 'x'"),
        (HEAD + "T: 0 : 0 : 1 1.5", r"t.pomdp:6:14: expected a probability, got '1.5' \(larger than 1\)"),
        (HEAD + "T: 0 : 0 : 1 -0.5", r"t.pomdp:6:14: expected a probability, got '-'"),
        (HEAD + "T: 0 : 0 : 1 .5", r"t.pomdp:6:14: expected a probability, got '.'"),
        (HEAD + "T: 0 : 7 : 1 0.5", r"t.pomdp:6:8: state number 7 out of range 0..2"),
        (HEAD + "T: jump identity", r"t.pomdp:6:4: unknown action 'jump'"),
        (HEAD + "O: 0 identity", r"t.pomdp:6:6: 'identity' is not allowed for O"),
        (HEAD + "R: 0 1 2 3", r"t.pomdp:6:1: 'R: a <matrix>' is allowed only in MDP files"),
        (HEAD + "T: 0 : 0\n 0.5 0.5", r"t.pomdp:7:9: expected a probability, got end of file"),
        (HEAD + "X: 0", r"t.pomdp:6:1: expected a T:, O: or R: entry, got 'X'"),
        (HEAD + "T: * identity\nstart: uniform", r"t.pomdp:7:1: 'start' must come before"),
        ("values: reward\nstates: 2\nactions: 2\nobservations: 2\nT: * identity",
         r"t.pomdp:5:1: missing 'discount:' line"),
        ("discount: 1.5\n", r"t.pomdp:1:11: discount must lie in \[0, 1\]"),
        ("discount: 0.9\nvalues: reward\nstates: a b a\n", r"duplicate states name 'a'"),
        (HEAD + "T: * identity\nO: * uniform\nO: * : 1 0.5 0.4", r"t.pomdp: O\[a=0\]\[s'=1\]: row sums to 0.9"),
        (HEAD + "T: 1 : 2 0.2 0.2 0.2\nO: * uniform", r"t.pomdp: T\[a=0\]\[s=0\]: row sums to 0"),
        (HEAD + "T: * identity\nT: 1 : 2 0.2 0.2 0.2\nO: * uniform", r"T\[a=1\]\[s=2\]: row sums to 0.6"),
    ],
)
def test_errors_name_line_and_column(text, match):
    with pytest.raises(PomdpFormatError, match=match):
        model(text)


def test_error_is_input_error_and_pomdpx_unsupported(tmp_path):
    from cbm_common import InputError

    p = tmp_path / "m.pomdpx"
    p.write_text("<pomdpx/>")
    with pytest.raises(InputError, match="PomdpX .* not supported"):
        read_pomdp(p)


# ------------------------------------------------------------------------------------ property test
@st.composite
def models(draw):
    S, A, O = (draw(st.integers(1, 4)) for _ in range(3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    sparse = draw(st.booleans())

    def stoch(shape):
        x = rng.dirichlet(np.ones(shape[-1]), shape[:-1])
        if sparse:
            x = np.where(rng.random(shape) < 0.4, 0.0, x)
            x[..., 0] += 1e-3
            x /= x.sum(-1, keepdims=True)
        return x

    named = draw(st.booleans())
    names = (lambda p, n: tuple(f"{p}{i}-x_" for i in range(n))) if named else (lambda p, n: ())
    return FinitePOMDP(stoch((A, S, S)), stoch((A, S, O)), np.round(rng.normal(size=(A, S)) * 10, 3) *
                       (rng.random((A, S)) < 0.7), draw(st.sampled_from([0.0, 0.5, 0.95, 1.0])),
                       stoch((S,)), names("s", S), names("a", A), names("o", O),
                       draw(st.sampled_from(["reward", "cost"])))


@settings(max_examples=60, deadline=None)
@given(m=models())
def test_write_then_read_gives_the_same_model(m):
    back = parse_pomdp(format_pomdp(m))
    assert back.allclose(m, atol=1e-14)
    assert (back.states, back.actions, back.observations) == (m.states, m.actions, m.observations)


def test_write_pomdp_file(tmp_path):
    m = model(HEAD + "T: * uniform\nO: * uniform\nR: 1 : 2 : * : * 3")
    write_pomdp(m, tmp_path / "m.pomdp")
    assert read_pomdp(tmp_path / "m.pomdp").allclose(m)


# ------------------------------------------------------------------------------------ .alpha
def test_alpha_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    al, ac = rng.normal(size=(5, 3)) * 1e3, np.array([0, 2, 1, 1, 0])
    write_alpha(tmp_path / "p.alpha", al, ac)
    text = (tmp_path / "p.alpha").read_text()
    assert text.split("\n")[0] == "0" and text.split("\n")[2] == ""        # action line, vector line, blank
    got_al, got_ac = read_alpha(tmp_path / "p.alpha")
    np.testing.assert_array_equal(got_al, al)
    np.testing.assert_array_equal(got_ac, ac)
    (tmp_path / "w.alpha").write_text("1\n1.0 2.0\n3.0\n\n0\n4 5 6\n")      # wrapped lines with n_states
    got_al, got_ac = read_alpha(tmp_path / "w.alpha", n_states=3)
    np.testing.assert_array_equal(got_al, [[1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize(
    ("text", "match"),
    [("x\n1 2\n", r"p.alpha:1:1: expected an action index"), ("0\n1 2\n\n1\n1 2 3\n", r"p.alpha:5:1: vector has 3"),
     ("0\n1 zz\n", r"p.alpha:2:3: expected an alpha-vector value, got 'zz'"), ("", "no alpha vectors")],
)
def test_alpha_errors(tmp_path, text, match):
    (tmp_path / "p.alpha").write_text(text)
    with pytest.raises(PomdpFormatError, match=match):
        read_alpha(tmp_path / "p.alpha")


def test_supplied_discount_fills_a_missing_line_but_never_overrides_one():
    body = "values: reward\nstates: 2\nactions: 1\nobservations: 1\nT: 0 identity\nO: 0 uniform\nR: 0 : * : * : * 1\n"
    with pytest.raises(PomdpFormatError, match="missing 'discount:'"):
        parse_pomdp(body)
    assert parse_pomdp(body, discount=0.5).discount == 0.5
    assert parse_pomdp("discount: 0.9\n" + body, discount=0.5).discount == 0.9
    with pytest.raises(PomdpFormatError, match="expected 'reward' or 'cost'"):
        parse_pomdp("discount: 0.9\n" + body.replace("reward", "rewards"))
    with pytest.raises(InputError, match="discount"):
        parse_pomdp(body, discount=1.5)
