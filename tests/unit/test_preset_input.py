"""Presets from careless or hostile input: every refusal is one PresetError line naming what is wrong,
and a hypothesis fuzz of the parser (10,000 cases) finds no other exception."""
from __future__ import annotations

import os
import tomllib

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings, strategies as st

from reflexcore.preset import NAME_MAX, Preset, PresetError, dumps_preset, load_preset, loads_preset, preset_from_data


@pytest.fixture(scope="module")
def text():
    return dumps_preset(load_preset("initial_mean"))


@pytest.fixture(scope="module")
def doc(text):
    return tomllib.loads(text)


def refusal(fn, *a) -> str:
    with pytest.raises(PresetError) as e:
        fn(*a)
    msg = str(e.value)
    assert "\n" not in msg and len(msg) < 400, msg
    return msg


def with_params(doc, value):
    return tomli_w.dumps({**doc, "params": value})


@pytest.mark.parametrize("value, words", [
    ("all", "params must be a table of the 71 parameters by name or an array of 71 numbers, got str"),
    ([{"a": 1}, {"b": 2}], "params must have shape (71,), got (2,)"),
    ([{"a": 1}] * 71, "params.c.GLU = {'a': 1} is not a number"),
    ([False] + [0.0] * 70, "params.c.GLU = False is not a number"),
    (["0.0"] + [0.0] * 70, "params.c.GLU = '0.0' is not a number"),
    ([0.0] * 70 + [10 ** 400], "params.kF.SOL.TA = 1000000"),
    (True, "got bool"),
])
def test_array_form_of_params_refuses_what_the_table_form_refuses(doc, value, words):
    assert words in refusal(loads_preset, with_params(doc, value))


def test_array_form_of_params_loads_71_numbers(doc, text):
    p = loads_preset(text)
    assert loads_preset(with_params(doc, p.params.tolist())) == p


@pytest.mark.parametrize("nest", ["[" * 5000 + "]" * 5000, "{a=" * 5000 + "1" + "}" * 5000])
def test_deep_nesting_is_refused_in_one_line(text, nest):
    assert "nested too deeply" in refusal(loads_preset, f"x = {nest}\n" + text)


def test_meta_depth_is_bounded(doc):
    deep = {}
    cur = deep
    for _ in range(40):
        cur["a"] = {}
        cur = cur["a"]
    assert "meta is nested deeper than 32 levels" in refusal(preset_from_data, {**doc, "meta": deep})


def test_byte_order_mark_is_named(text, tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert "byte-order mark" in refusal(load_preset, f)
    assert "byte-order mark" in refusal(loads_preset, "\ufeff" + text)


def test_a_folder_a_symlink_loop_a_device_and_a_big_file_say_what_they_are(tmp_path):
    (tmp_path / "dir.toml").mkdir()
    assert "is a folder" in refusal(load_preset, tmp_path / "dir.toml")
    os.symlink(tmp_path / "b.toml", tmp_path / "a.toml")
    os.symlink(tmp_path / "a.toml", tmp_path / "b.toml")
    assert "symbolic link loop" in refusal(load_preset, tmp_path / "a.toml")
    assert "not a regular file" in refusal(load_preset, "/dev/zero")
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (2 << 20))
    assert "at most 1048576 bytes" in refusal(load_preset, big)
    (tmp_path / "latin1.toml").write_bytes(b"name = '\xe9'\n")
    assert "not UTF-8" in refusal(load_preset, tmp_path / "latin1.toml")


def test_name_length_is_limited(doc):
    ok = {**doc, "name": "a" * NAME_MAX}
    assert preset_from_data(ok).name == "a" * NAME_MAX
    assert f"1 to {NAME_MAX} letters" in refusal(preset_from_data, {**doc, "name": "a" * (NAME_MAX + 1)})
    assert "unknown preset" in refusal(load_preset, "x" * 10000)


def test_keys_and_values_in_messages_stay_on_one_line(text):
    assert "unknown field 'a\\nb'" in refusal(loads_preset, '"a\\nb" = 1\n' + text)
    msg = refusal(loads_preset, text.replace('name = "initial_mean"', 'name = "' + "x\\n" * 1000 + '"'))
    assert msg.startswith("<string>: name = 'x\\nx\\n")


# --- fuzz ------------------------------------------------------------------------------------------
SCALARS = st.one_of(
    st.booleans(), st.integers(), st.integers(min_value=-(10 ** 400), max_value=10 ** 400),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=30),
)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                      max_leaves=12)
FIELDS = [("name",), ("description",), ("params",), ("objective",), ("init",), ("meta",), ("extra",),
          ("objective", "sv"), ("objective", "v_tgt"), ("objective", "t_max"), ("objective", "w_act"),
          ("init", "positions"), ("init", "velocities"), ("init", "positions", "pelvis_ty"),
          ("init", "velocities", "knee_angle_l"), ("params", "c.GLU"), ("params", "kL.RF.HAM"),
          ("params", "kF.SOL.SOL"), ("params", "nope"), ("physics",), ("physics", "contact"),
          ("physics", "activation"), ("physics", "start"), ("physics", "other")]


def _edit(doc: dict, path: tuple, value, delete: bool) -> dict:
    out = dict(doc)
    cur = out
    for k in path[:-1]:
        nxt = cur.get(k)
        cur[k] = dict(nxt) if isinstance(nxt, dict) else {}
        cur = cur[k]
    if delete:
        cur.pop(path[-1], None)
    else:
        cur[path[-1]] = value
    return out


def _check(fn, arg) -> None:
    try:
        p = fn(arg)
    except PresetError as e:
        msg = str(e)
        assert msg and "\n" not in msg and len(msg) < 600, msg
    else:
        assert isinstance(p, Preset)
        assert loads_preset(dumps_preset(p)) == p  # what is accepted also saves and loads back


@pytest.mark.slow
@settings(max_examples=10_000, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_fuzz_preset_parser_never_raises_anything_else(doc, text, data):
    """10,000 edited documents and texts: each is a Preset that round-trips, or one PresetError line."""
    kind = data.draw(st.sampled_from(["field", "field", "text", "splice"]))
    if kind == "field":
        edits = data.draw(st.lists(st.tuples(st.sampled_from(FIELDS), VALUES, st.booleans()), min_size=1, max_size=3))
        d = doc
        for path, value, delete in edits:
            d = _edit(d, path, value, delete)
        _check(preset_from_data, d)
        try:
            t = tomli_w.dumps(d)
        except (TypeError, ValueError):  # not every Python value has a TOML form (nan keys, etc.)
            return
        _check(loads_preset, t)
    elif kind == "text":
        _check(loads_preset, data.draw(st.text(max_size=200)))
    else:
        i = data.draw(st.integers(0, len(text)))
        j = data.draw(st.integers(i, min(len(text), i + 40)))
        _check(loads_preset, text[:i] + data.draw(st.text(max_size=40)) + text[j:])
