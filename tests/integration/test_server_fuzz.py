"""Hypothesis fuzz of every server-side handler a browser can trigger: viser's update and upload
handlers behind the guard (messages decoded from the wire format), and the TunerApp methods the
widget callbacks call. 10,000 cases in all; no traceback, every refusal one line, state in range."""
from __future__ import annotations

import asyncio
import time

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from reflexcore import pathway
from ui_client import RawClient, wait_for

# JSON/msgpack-like values a client can put on the wire
SCALARS = (st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats(allow_nan=True, allow_infinity=True)
           | st.text(max_size=40) | st.binary(max_size=40))
VALUES = st.recursive(SCALARS, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
                      max_leaves=12)
FIELDS = st.sampled_from(["value", "value", "value", "removed", "update_cb", "sync_cb", "min", "max", "step",
                          "label", "visible", "disabled", "options", "is_button", "uuid", "order"]) | st.text(max_size=10)
# buttons whose click starts real work (an optimisation process, a viewer, a file) get every value but a click
COSTLY = ("opt_start", "rerun_web_btn", "rrd_btn", "export_btn", "opt_load", "shot_btn", "robust_btn")
# the server's own threads (simulation, optimiser) use `random` while cases run: not the strategies
pytestmark = pytest.mark.filterwarnings("ignore::hypothesis.errors.HypothesisDeprecationWarning")
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
                derandomize=True, database=None)


@pytest.fixture(scope="module")
def tuner(tmp_path_factory):
    from app.ui.server import serve

    server, app = serve(host="127.0.0.1", port=0, preset="walk_fwd_mujoco", workdir=tmp_path_factory.mktemp("work"))
    app.refusals = []
    app.guard.on_refuse = lambda cid, text: app.refusals.append(text)
    with RawClient(f"ws://127.0.0.1:{server.get_port()}") as c:
        c.hello()
        cid = max(wait_for(lambda: set(server.get_clients()), what="the fuzz client to register"))
        yield server, app, cid
    app.close()
    server.stop()


def _dispatch(server, cid, raw: bytes) -> None:
    """Decode raw bytes as viser does and run the registered handlers on viser's event loop."""
    from viser import _messages

    try:
        message = _messages.Message.deserialize(raw)
    except Exception:  # noqa: BLE001 - a frame viser cannot decode closes the connection (one log line)
        return
    ws = server._websock_server
    fut = asyncio.run_coroutine_threadsafe(ws._handle_incoming_message(cid, message), ws._background_event_loop)
    fut.result(timeout=10)


def _targets(app):
    costly = {id(getattr(app.panels, k)) for k in COSTLY}
    rules = sorted(app.guard.rules.items())
    return [(u, id(r.handle) in costly) for u, r in rules] + [("no-such-uuid", False)]


def _check_invariants(app, snapshot):
    pathway.validate_vector(app.state.params)
    assert 0.1 <= app.playback.speed <= 4.0
    for r in app.guard.rules.values():
        assert not r.handle._impl.removed
    for uuid, (cbs, sync) in snapshot.items():
        impl = app.guard.rules[uuid].handle._impl
        assert impl.update_cb == cbs and impl.sync_cb is sync


def test_fuzz_gui_updates(tuner, capfd):
    server, app, cid = tuner
    targets = _targets(app)
    snapshot = {u: (list(r.handle._impl.update_cb), r.handle._impl.sync_cb) for u, r in app.guard.rules.items()}

    @settings(max_examples=6000, **SETTINGS)
    @given(st.integers(0, len(targets) - 1), st.dictionaries(FIELDS, VALUES, max_size=3) | VALUES)
    def case(k, updates):
        uuid, costly = targets[k]
        if costly and isinstance(updates, dict) and updates.get("value") is True:
            updates = dict(updates, value=False)
        raw = msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})
        _dispatch(server, cid, raw)

    case()
    time.sleep(2.0)  # callbacks of accepted edits run on viser's thread pool
    _check_invariants(app, snapshot)
    assert app.refusals and all(t and "\n" not in t and len(t) <= 300 for t in app.refusals)
    err = capfd.readouterr().err
    assert "Traceback" not in err, err[-3000:]


def test_fuzz_uploads(tuner, capfd):
    server, app, cid = tuner
    up = app.panels.import_btn._impl.uuid
    ids = st.sampled_from([up, "other", ""]) | st.text(max_size=8)
    ints = st.integers(-2**63, 2**64 - 1) | st.sampled_from([0, 1, 512, 10**6, 10**6 + 1, 5 * 10**7])

    @settings(max_examples=2000, **SETTINGS)
    @given(st.booleans(), ids, st.sampled_from(["t1", "t2", "t3"]), ints, ints, VALUES, st.binary(max_size=2000))
    def case(start, comp, transfer, size, parts, name, content):
        if start:
            msg = {"type": "FileTransferStartUpload", "source_component_uuid": comp, "transfer_uuid": transfer,
                   "filename": name, "mime_type": "text/plain", "part_count": parts, "size_bytes": size}
        else:
            msg = {"type": "FileTransferPart", "source_component_uuid": comp, "transfer_uuid": transfer,
                   "part_index": parts, "content": content}
        _dispatch(server, cid, msgspec.msgpack.encode(msg))
        assert all(s["total_bytes"] <= app.guard.max_upload_bytes
                   for s in server.gui._current_file_upload_states.values())

    case()
    time.sleep(1.0)
    assert all(t and "\n" not in t for t in app.refusals)
    assert "Traceback" not in capfd.readouterr().err


def test_fuzz_app_handlers(tuner, capfd):
    """The methods widget callbacks call, with anything: accepted, or InputError with one line."""
    from app.ui.validation import InputError

    server, app, cid = tuner
    calls = {
        "set_param": lambda a, b: app.set_param(a, b), "set_position": lambda a, b: app.set_position(a, b),
        "set_velocity": lambda a, b: app.set_velocity(a, b), "transport": lambda a, b: app.transport(a),
        "set_speed": lambda a, b: app.set_speed(b), "load_preset_name": lambda a, b: app.load_preset_name(a),
        "set_opt_field": lambda a, b: app.set_opt_field(a, b), "export_text": lambda a, b: app.export_text(a),
        "set_follow": lambda a, b: app.set_follow(b), "set_overlay": lambda a, b: app.set_overlay("grf", b),
        "plot_leg": lambda a, b: app.panels.plots.set_leg(a), "plot_muscle": lambda a, b: app.panels.plots.set_shown("GLU", b),
        "reset_target": lambda a, b: app.reset_target(a), "import": lambda a, b: app.import_preset("x.toml", b),
    }
    names = st.sampled_from(list(pathway.PARAM_NAMES[:5]) + ["knee_angle_r", "Play", "Step", "walk_fwd_mujoco", "popsize",
                                                              "sigma", "right", "GLU"]) | VALUES
    refused = []

    @settings(max_examples=2000, **SETTINGS)
    @given(st.sampled_from(sorted(calls)), names, VALUES | st.floats(-3, 3))
    def case(which, a, b):
        try:
            calls[which](a, b)
        except InputError as e:
            refused.append(str(e))

    case()
    time.sleep(1.0)
    assert refused and all(t and "\n" not in t and len(t) <= 400 for t in refused), \
        [t for t in refused if "\n" in t or len(t) > 400][:3]
    pathway.validate_vector(app.state.params)
    assert "Traceback" not in capfd.readouterr().err
