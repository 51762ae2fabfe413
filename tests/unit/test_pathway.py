"""The reflex pathway table: counts, order, bounds, validation messages, reference excitation."""
import numpy as np
import pytest

from reflexcore import pathway as pw
from reflexcore.names import MUSCLE_BASES


def test_counts_and_split():
    assert len(pw.PATHWAYS) == 31
    kinds = [p.kind for p in pw.PATHWAYS]
    assert kinds.count("homonymous") == 9 and kinds.count("antagonistic") == 22
    assert len(pw.PARAMS) == 71 == len(set(pw.PARAM_NAMES))
    assert [p.kind for p in pw.PARAMS].count("c") == 9
    assert pw.LOWER.shape == pw.UPPER.shape == (71,)


def test_table_matches_paper():
    table = {
        "GLU": "GLU ILI RF", "ILI": "ILI GLU HAM", "RF": "RF GLU HAM BF GAS", "HAM": "HAM ILI RF VAS",
        "BF": "BF RF VAS", "VAS": "VAS HAM BF GAS", "GAS": "GAS RF VAS TA", "TA": "TA GAS SOL", "SOL": "SOL TA",
    }
    got = [(p.target, p.source) for p in pw.PATHWAYS]
    want = [(t, s) for t, srcs in table.items() for s in srcs.split()]
    assert got == want
    for p in pw.PATHWAYS:
        assert (p.kind == "homonymous") == (p.source == p.target)


def test_vector_order():
    names = pw.PARAM_NAMES
    assert names[:7] == ("c.GLU", "kL.GLU.GLU", "kF.GLU.GLU", "kL.GLU.ILI", "kF.GLU.ILI", "kL.GLU.RF", "kF.GLU.RF")
    assert names[7] == "c.ILI"
    assert names[-5:] == ("c.SOL", "kL.SOL.SOL", "kF.SOL.SOL", "kL.SOL.TA", "kF.SOL.TA")
    for i, p in enumerate(pw.PARAMS):
        assert p.index == i


def test_bounds_and_signs():
    for p in pw.PARAMS:
        if p.kind == "c":
            assert (p.lower, p.upper) == (-1, 1) and p.pathway_index is None and p.source is None
        elif p.kind == "kF":
            assert (p.lower, p.upper) == (-2, 2)
        elif p.source == p.target:
            assert (p.lower, p.upper) == (0, 2)
        else:
            assert (p.lower, p.upper) == (-2, 0)


def test_delays():
    d = dict(zip(MUSCLE_BASES, pw.TARGET_DELAY))
    assert d["glut_max"] == d["iliopsoas"] == 0.010
    assert d["hamstrings"] == d["rect_fem"] == 0.015
    assert d["vasti"] == d["bifemsh"] == 0.020
    assert d["gastroc"] == d["soleus"] == d["tib_ant"] == 0.035
    for p in pw.PATHWAYS:
        assert p.delay == pw.DELAY[p.target]
    steps = dict(zip(MUSCLE_BASES, pw.delay_steps(0.002)))
    assert steps["glut_max"] == 5 and steps["rect_fem"] == 8 and steps["vasti"] == 10 and steps["soleus"] == 18
    assert list(pw.delay_steps(0.0005)) == [round(x / 0.0005) for x in pw.TARGET_DELAY]
    assert np.all(np.abs(pw.delay_steps(0.002) * 0.002 - pw.TARGET_DELAY) <= 0.001 + 1e-12)


def test_kernel_index_arrays():
    for k, p in enumerate(pw.PATHWAYS):
        assert MUSCLE_BASES[pw.TARGET_INDEX[k]] == pw.MUSCLE_KEYS[p.target]
        assert MUSCLE_BASES[pw.SOURCE_INDEX[k]] == pw.MUSCLE_KEYS[p.source]
        assert pw.PARAM_NAMES[pw.KL_INDEX[k]] == f"kL.{p.target}.{p.source}"
        assert pw.PARAM_NAMES[pw.KF_INDEX[k]] == f"kF.{p.target}.{p.source}"
    for i, b in enumerate(MUSCLE_BASES):
        assert pw.PARAM_NAMES[pw.C_INDEX[i]] == f"c.{pw.KEY_OF_BASE[b]}"


def test_validation_messages():
    with pytest.raises(pw.ParameterError, match=r"kL\.TA\.SOL = 0\.3 out of range \[-2, 0\] \(antagonistic length gains must be <= 0\)"):
        pw.validate_value("kL.TA.SOL", 0.3)
    with pytest.raises(pw.ParameterError, match=r"kL\.SOL\.SOL = -0\.1 out of range \[0, 2\]"):
        pw.validate_value("kL.SOL.SOL", -0.1)
    with pytest.raises(pw.ParameterError, match=r"c\.GLU = 1\.5 out of range \[-1, 1\]"):
        pw.validate_value("c.GLU", 1.5)
    with pytest.raises(pw.ParameterError, match=r"kF\.TA\.SOL = -3 out of range \[-2, 2\]"):
        pw.validate_value("kF.TA.SOL", -3.0)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(pw.ParameterError, match="not finite"):
            pw.validate_value("c.TA", bad)
    with pytest.raises(pw.ParameterError, match="did you mean kL.TA.SOL"):
        pw.validate_value("kL.TA.SOLL", 0.0)
    x = np.zeros(71)
    assert pw.validate_vector(x).shape == (71,)
    x[pw.PARAM_INDEX["kL.RF.HAM"]] = 0.1
    with pytest.raises(pw.ParameterError, match="kL.RF.HAM"):
        pw.validate_vector(x)
    with pytest.raises(pw.ParameterError, match="shape"):
        pw.validate_vector(np.zeros(70))


def test_validate_rows_matches_validate_vector():
    """The batch check accepts what every row's check accepts, and raises the first bad row's message."""
    rng = np.random.default_rng(1)
    P = rng.uniform(pw.LOWER, pw.UPPER, (6, 71))
    assert np.array_equal(pw.validate_rows(P), P)
    edge = np.stack([pw.LOWER, pw.UPPER])  # the bounds themselves are allowed
    pw.validate_rows(edge)
    P[4, pw.PARAM_INDEX["kL.RF.HAM"]] = 0.1  # antagonistic kL must be <= 0
    P[2, pw.PARAM_INDEX["c.GLU"]] = np.nan
    with pytest.raises(pw.ParameterError) as err:
        pw.validate_rows(P)
    with pytest.raises(pw.ParameterError) as ref:
        pw.validate_vector(P[2])
    assert str(err.value) == str(ref.value) and "c.GLU" in str(err.value)
    with pytest.raises(pw.ParameterError, match="shape"):
        pw.validate_rows(np.zeros((3, 70)))


def test_dict_vector_round_trip():
    rng = np.random.default_rng(0)
    x = rng.uniform(pw.LOWER, pw.UPPER)
    d = pw.dict_from_vector(x)
    assert list(d) == list(pw.PARAM_NAMES)
    assert np.array_equal(pw.vector_from_dict(d), x)
    d.pop("c.GLU")
    with pytest.raises(pw.ParameterError, match="missing parameter 'c.GLU'"):
        pw.vector_from_dict(d)
    y = pw.vector_from_dict(d, allow_missing=True, default=x)
    assert np.array_equal(y, x)
    assert pw.vector_from_dict({"c.TA": -0.2}, allow_missing=True)[pw.PARAM_INDEX["c.TA"]] == -0.2
    with pytest.raises(pw.ParameterError, match="unknown parameter 'kL.GLU.GLUT'.*kL.GLU.GLU"):
        pw.vector_from_dict({"kL.GLU.GLUT": 1.0}, allow_missing=True)


def test_clip_vector():
    x = np.full(71, 5.0)
    assert np.array_equal(pw.clip_vector(x), pw.UPPER)
    assert np.array_equal(pw.clip_vector(-x), pw.LOWER)


def test_excitation_reference_hand_case():
    i = pw.MUSCLE_INDEX
    p = pw.vector_from_dict({
        "c.SOL": 0.05, "kF.SOL.SOL": 1.2, "kL.SOL.TA": -0.5,
        "c.TA": -0.2, "kL.TA.TA": 1.1, "kF.TA.SOL": -0.3,
        "c.VAS": 0.9, "kF.VAS.VAS": 1.0,
        "c.GLU": -0.5,
    }, allow_missing=True)
    L = np.full(9, 1.0)
    F = np.zeros(9)
    L[i["TA"]] = 0.9
    F[i["SOL"]] = 0.5
    F[i["VAS"]] = 0.4
    u = pw.excitation_reference(p, L, F)
    want = np.zeros(9)
    want[i["SOL"]] = 0.05 + 1.2 * 0.5 - 0.5 * (0.9 - 0.5)          # 0.45
    want[i["TA"]] = -0.2 + 1.1 * (0.9 - 0.5) - 0.3 * 0.5            # 0.09
    want[i["VAS"]] = 1.0                                            # 0.9 + 0.4 clipped
    want[i["GLU"]] = 0.0                                            # -0.5 clipped
    assert np.allclose(u, want, atol=1e-12)
    # batched inputs broadcast
    ub = pw.excitation_reference(p, np.stack([L, L]), np.stack([F, F]))
    assert ub.shape == (2, len(MUSCLE_BASES)) and np.allclose(ub, want)


@pytest.mark.parametrize("n", [3, 23, 40, 500])
def test_short_list_keeps_a_message_of_names_on_one_short_line(n):
    """pathway.short_list: the names that fit in the limit, then how many were left out; a short list whole."""
    names = [f"preset_name_{i:03d}" for i in range(n)]
    text = pw.short_list(names, limit=240)
    assert len(text) <= 240 and "\n" not in text
    if len(", ".join(names)) <= 240:
        assert text == ", ".join(names)
    else:
        shown, more = text.split(", ... and ")
        left = int(more.split()[0])
        assert shown.split(", ") == names[:n - left] and left >= 1


def test_short_repr_quotes_any_value_on_one_short_line():
    """pathway.short_repr: a multi-line value folds to one line, a long one is cut to n characters, and a value
    whose repr raises still yields a message (its type), so no refusal becomes a traceback."""
    class BadRepr:
        def __repr__(self):
            raise RuntimeError("no repr")

    assert pw.short_repr("a\nb\t c") == "'a\\nb\\t c'"
    assert pw.short_repr(["x\n"] * 3) == "['x\\n', 'x\\n', 'x\\n']"
    folded = pw.short_repr(type("M", (), {"__repr__": lambda s: "line one\n  line two"})())
    assert folded == "line one line two"
    long = pw.short_repr("y" * 500, 40)
    assert len(long) == 40 and long.endswith("...")
    assert pw.short_repr(BadRepr()) == "<BadRepr>"
