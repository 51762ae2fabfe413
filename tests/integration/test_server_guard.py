"""The websocket whitelist (app.ui.guard) against crafted messages from a real websocket client on a
real tuner server: viser-internal fields, unknown widgets, out-of-range values, oversized uploads.
The server's state must not change and later edits must still work."""
from __future__ import annotations

import threading
import time

import msgspec
import numpy as np
import pytest

from reflexcore.preset import dumps_preset, load_preset
from ui_client import RawClient, encode, raw_update, wait_for


@pytest.fixture(scope="module")
def tuner(tmp_path_factory):
    from app.ui.server import serve

    server, app = serve(host="127.0.0.1", port=0, preset="walk_fwd_mujoco", workdir=tmp_path_factory.mktemp("work"))
    app.refusals = []
    inner = app.guard.on_refuse

    def spy(client_id, text):
        app.refusals.append((client_id, text))
        inner(client_id, text)
    app.guard.on_refuse = spy
    yield server, app
    app.close()
    server.stop()


@pytest.fixture()
def client(tuner):
    server, app = tuner
    before = set(server.get_clients())
    with RawClient(f"ws://127.0.0.1:{server.get_port()}") as c:
        c.hello()
        new = wait_for(lambda: set(server.get_clients()) - before, what="the client to register")
        c.id = max(new)
        yield c


def refusals_of(app, client_id):
    return [t for c, t in app.refusals if c == client_id]


def test_internal_fields_and_bad_values_refused_then_edits_work(tuner, client):
    server, app = tuner
    name = "kL.GLU.GLU"  # [0, 2]
    h = app.panels.sliders[name]
    impl = h._impl
    before = app.state.value(name)
    params0, gen0 = app.state.params.copy(), app.state.generation
    cbs, sync = list(impl.update_cb), impl.sync_cb
    lo, hi = h.min, h.max
    imp = app.panels.import_btn._impl
    crafted = [
        raw_update(impl.uuid, {"removed": True}),
        raw_update(impl.uuid, {"update_cb": []}),
        raw_update(impl.uuid, {"sync_cb": None}),
        raw_update(impl.uuid, {"value": 1.0, "min": -100.0}),  # a value smuggled with a limit change
        raw_update(impl.uuid, {"max": 100.0}),
        raw_update(impl.uuid, {"value": 5.0}),
        raw_update(impl.uuid, {"value": -0.5}),
        raw_update(impl.uuid, {"value": "1.0"}),
        raw_update(impl.uuid, {"value": float("nan")}),
        raw_update(impl.uuid, []),
        raw_update(imp.uuid, {"removed": True}),          # the import button (disabled imports for all)
        raw_update(app.panels.speed._impl.uuid, {"value": 100.0}),
        raw_update("no-such-widget", {"value": 1.0}),
        raw_update(app.panels.metrics_md._impl.uuid, {"content": "pwned"}),
    ]
    for k, raw in enumerate(crafted, 1):
        client.send(raw)
        wait_for(lambda: len(refusals_of(app, client.id)) >= k, what=f"refusal {k}")
    texts = refusals_of(app, client.id)
    assert all("\n" not in t and t for t in texts)
    assert any("only its value may be set, not removed" in t for t in texts)
    assert any("kL.GLU.GLU = 5 out of range [0, 2]" in t for t in texts)
    assert any("playback speed" in t or "Speed (x) = 100" in t for t in texts)
    # nothing changed: viser's fields, our state, the other widgets
    assert not impl.removed and impl.update_cb == cbs and impl.sync_cb is sync and (h.min, h.max) == (lo, hi)
    assert not imp.removed and app.panels.metrics_md.content != "pwned"
    assert app.state.value(name) == before and np.array_equal(app.state.params, params0)
    assert app.state.generation == gen0 and app.playback.speed == 1.0 and h.value == before
    # a valid edit from the same client still goes through viser and our callback
    client.send(raw_update(impl.uuid, {"value": 1.25}))
    wait_for(lambda: app.state.value(name) == 1.25, what="the valid edit to apply")
    assert app.state.generation > gen0 and h.value == 1.25
    client.send(raw_update(app.panels.speed._impl.uuid, {"value": 2.0}))
    wait_for(lambda: app.playback.speed == 2.0, what="the speed edit")
    app.reset_all()
    app.set_speed(1.0)
    app.panels.speed.value = 1.0


def test_unregistered_client_changes_nothing(tuner):
    """A connection that never sends its camera (viser would store its value without our callback)."""
    server, app = tuner
    name = "c.GLU"
    h = app.panels.sliders[name]
    before = h.value
    with RawClient(f"ws://127.0.0.1:{server.get_port()}") as c:
        c.send(raw_update(h._impl.uuid, {"value": 0.9}))
        time.sleep(0.5)
    assert h.value == before and app.state.value(name) == before


def _start_upload(uuid, transfer, size, parts, name="big.toml"):
    from viser import _messages
    return encode(_messages.FileTransferStartUpload(uuid, transfer, name, "application/toml", parts, size))


def _part(uuid, transfer, i, content):
    from viser import _messages
    return encode(_messages.FileTransferPart(uuid, transfer, i, content))


def test_upload_over_limit_refused_before_buffering(tuner, client):
    from app.ui.guard import MAX_UPLOAD_BYTES

    server, app = tuner
    uuid = app.panels.import_btn._impl.uuid
    n0 = len(refusals_of(app, client.id))
    client.send(_start_upload(uuid, "t-big", 60_000_000, 115))
    wait_for(lambda: len(refusals_of(app, client.id)) > n0, what="the refusal")
    assert f"big.toml: file too large (60000000 bytes > {MAX_UPLOAD_BYTES})" in refusals_of(app, client.id)[-1]
    client.send(_part(uuid, "t-big", 0, b"x" * 500_000))
    time.sleep(0.3)
    assert "t-big" not in server.gui._current_file_upload_states and app.guard.transfers_in_flight() == 0
    # a transfer that declares little and sends more is dropped at the part that overflows
    client.send(_start_upload(uuid, "t-liar", 1000, 1, name="liar.toml"))
    client.send(_part(uuid, "t-liar", 0, b"y" * 400_000))
    wait_for(lambda: any("exceed the size it declared" in t for t in refusals_of(app, client.id)), what="refusal")
    assert "t-liar" not in server.gui._current_file_upload_states and app.guard.transfers_in_flight() == 0
    # a message larger than a browser ever sends closes that connection, the server stays up
    with RawClient(f"ws://127.0.0.1:{server.get_port()}") as big:
        big.hello()
        big.send(_part(uuid, "t-x", 0, b"z" * 3_000_000))
        wait_for(lambda: not big._thread.is_alive(), what="the oversized connection to close")
    client.send(raw_update(app.panels.sliders["c.GLU"]._impl.uuid, {"value": 0.2}))
    wait_for(lambda: app.state.value("c.GLU") == 0.2, what="an edit after the refusals")
    app.reset_all()


def test_upload_within_limit_imports(tuner, client):
    server, app = tuner
    uuid = app.panels.import_btn._impl.uuid
    text = dumps_preset(load_preset("walk_fwd_mujoco")).replace('name = "walk_fwd_mujoco"', 'name = "wire_import"').encode()
    client.send(_start_upload(uuid, "t-ok", len(text), 1, name="wire_import.toml"))
    client.send(_part(uuid, "t-ok", 0, text))
    wait_for(lambda: app.state.preset.name == "wire_import", what="the upload to import")
    assert "wire_import" in app.library.names() and app.guard.transfers_in_flight() == 0
    app.load_preset_name("walk_fwd_mujoco")


def test_imported_presets_are_bounded():
    from app.ui.server import PresetLibrary

    p = load_preset("walk_fwd_mujoco")
    lib = PresetLibrary(max_imported=5)
    import dataclasses
    keys = [lib.add(dataclasses.replace(p, name=f"imp{k}"), keep="imp0") for k in range(12)]
    assert len(lib.imported) == 5
    assert "imp0" in lib.imported and keys[-1] in lib.imported  # the loaded one and the newest stay
    assert "imp1" not in lib.imported and lib.names()[-1] == "imp11"


def test_malformed_frames_close_only_that_connection(tuner, client, caplog):
    server, app = tuner
    with RawClient(f"ws://127.0.0.1:{server.get_port()}") as bad:
        bad.send(b"\xc1 not msgpack")
        wait_for(lambda: not bad._thread.is_alive(), what="the malformed connection to close")
    with RawClient(f"ws://127.0.0.1:{server.get_port()}") as bad:
        bad.send(msgspec.msgpack.encode({"type": "NoSuchMessage"}))
        wait_for(lambda: not bad._thread.is_alive(), what="the second malformed connection to close")
    client.send(raw_update(app.panels.sliders["c.VAS"]._impl.uuid, {"value": 0.3}))
    wait_for(lambda: app.state.value("c.VAS") == 0.3, what="an edit after malformed frames")
    recs = [r for r in caplog.records if r.name == "websockets.server"]
    assert any("closed a connection" in r.getMessage() and "DecodeError" in r.getMessage() for r in recs)
    assert all(r.exc_info is None and "\n" not in r.getMessage() for r in recs)  # one line, no traceback
    app.reset_all()


def click_message(name, origin, direction, instance=None) -> bytes:
    return msgspec.msgpack.encode({"type": "SceneNodeClickMessage", "name": name, "instance_index": instance,
                                   "ray_origin": origin, "ray_direction": direction, "screen_pos": [0.5, 0.5],
                                   "modifier": None, "owner": ""})


def test_scene_clicks_need_a_clickable_node_and_a_finite_ray(tuner, client):
    """A click on the muscles names one; a bad ray is refused in one line; an unknown node is ignored."""
    server, app = tuner
    tubes = app.scene.muscles
    tubes.select(None)
    n0 = len(refusals_of(app, client.id))
    # (a ray of non-numbers never gets here: viser's decoder closes that connection)
    for origin, direction, inst in (([0, float("inf"), 0], [0, 1, 0], 0), ([0, float("nan"), 0], [0, 1, 0], 0),
                                    ([0, -3, 1], [0, 0, 0], 0), ([0, -3, 1], [0, 1, 0], -4),
                                    ([0, 1e9, 0], [0, 1, 0], 0)):
        client.send(click_message(tubes.handle.name, origin, direction, inst))
    wait_for(lambda: len(refusals_of(app, client.id)) >= n0 + 5, what="five refusals")
    texts = refusals_of(app, client.id)[n0:]
    assert all("\n" not in t for t in texts) and any("click ray direction must not be zero" in t for t in texts)
    client.send(click_message("/bodies/pelvis", [0, -3, 1], [0, 1, 0], 0))  # not clickable: dropped
    time.sleep(0.5)
    assert tubes.selected is None and len(refusals_of(app, client.id)) == n0 + 5
    k = int(np.flatnonzero(tubes.seg_owner == 7)[0])  # a segment of soleus_r
    client.send(click_message(tubes.handle.name, [0, -3, 1], [0, 1, 0], k))
    wait_for(lambda: tubes.selected == 7, what="soleus_r picked")
    wait_for(lambda: "soleus_r" in app.panels.muscle_md.content, what="the page's muscle line")


def test_an_edit_applies_the_value_sent_though_the_server_moved_the_widget_first(tuner, client):
    """viser stores a browser's value, then runs the widget's callback on its thread pool; the clock
    rewrites the time slider ten times a second in between. The seek must get the sent time."""
    server, app = tuner
    wait_for(lambda: app.final, 60, "the full run")
    with app.lock:
        app.playback.reset()
    h = app.panels.time_slider
    pool = server.gui._thread_executor
    gate, running = threading.Event(), threading.Semaphore(0)

    def occupy():
        running.release()
        gate.wait(30)
    for _ in range(pool._max_workers):  # every worker busy: the edit's callback waits in the queue
        pool.submit(occupy)
    for _ in range(pool._max_workers):
        assert running.acquire(timeout=20)
    try:
        with app.lock:  # the clock writes under the lock: it cannot overwrite the stored value unseen
            client.send(raw_update(h._impl.uuid, {"value": 3.5}))
            wait_for(lambda: h.value == 3.5, what="viser to store the sent value")
            h.value = 0.0  # what the clock writes while playback still stands at 0 s
    finally:
        gate.set()
    wait_for(lambda: app.playback.t == pytest.approx(3.5), what="the seek to the sent time")
    wait_for(lambda: h.value == pytest.approx(3.5), what="the clock to show it")
    with app.lock:
        app.playback.reset()


def test_the_time_step_is_chosen_from_the_page_and_the_run_is_that_steps(tuner, client):
    """The Time step dropdown: a step outside its choices is refused and changes nothing; "0.5 ms" re-simulates,
    and the run the page plays is reflexcore's own run of the preset at 0.5 ms (walk_fwd_mujoco falls there,
    measured at 13.1 s, where it walks 30 s at 1 ms); "1 ms" brings the 30 s walk back."""
    from reflexcore.simulator import simulate

    server, app = tuner
    p = load_preset("walk_fwd_mujoco")
    uuid = app.panels.timestep_dd._impl.uuid
    wait_for(lambda: app.final, 60, "the full run")
    gen0 = app.state.generation
    client.send(raw_update(uuid, {"value": "0.7 ms"}))
    wait_for(lambda: refusals_of(app, client.id), what="the refusal")
    assert app.state.timestep == 0.001 and app.state.generation == gen0
    client.send(raw_update(uuid, {"value": "0.5 ms"}))
    wait_for(lambda: app.state.timestep == 0.0005, what="the step on the server")
    wait_for(lambda: app.final and app.rollout is not None and app.rollout.timestep == 0.0005, 120, "the 0.5 ms run")
    ref = simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=p.physics, timestep=0.0005)
    assert ref.fell and app.rollout.fell and float(app.rollout.t_sim) == pytest.approx(float(ref.t_sim), abs=1e-9)
    assert "time step 0.5 ms" in app.summary_markdown()
    client.send(raw_update(uuid, {"value": "1 ms"}))
    wait_for(lambda: app.state.timestep == 0.001, what="the step back")
    wait_for(lambda: app.final and app.rollout is not None and app.rollout.timestep == 0.001, 120, "the 1 ms run")
    assert not app.rollout.fell
    assert float(app.rollout.t_sim) == pytest.approx(30.0)


def test_the_fine_step_hop_imported_into_the_tuner_hops_at_half_a_millisecond(tuner):
    """What the README's Time step bullet promises: docs/search-files/hop_bkw_fine.toml imported into the tuner and
    run at 0.5 ms hops the whole 30 s (the summary's gait class), where at 1 ms it falls."""
    from pathlib import Path

    server, app = tuner
    f = Path(__file__).resolve().parents[2] / "docs" / "search-files" / "hop_bkw_fine.toml"
    try:
        app.import_preset(f.name, f.read_bytes())
        app.set_timestep("0.5 ms")
        wait_for(lambda: app.final and app.rollout is not None and app.rollout.timestep == 0.0005
                 and app.state.name == "hop_bkw_fine", 120, "the imported hop's 0.5 ms run")
        assert not app.rollout.fell and float(app.rollout.t_sim) == pytest.approx(30.0)
        assert "hop" in app.full.text, app.full.text
        app.set_timestep("1 ms")
        wait_for(lambda: app.final and app.rollout is not None and app.rollout.timestep == 0.001, 120, "the 1 ms run")
        assert app.rollout.fell
    finally:
        app.set_timestep("1 ms")
        app.load_preset_name("walk_fwd_mujoco")


def test_hop_bkw_hops_in_the_tuner_on_its_physics_with_the_limits_solved_with_the_contact(tuner):
    """hop_bkw chosen in the tuner runs on its own physics, joint limits solved with the contact: the page's run
    is reflexcore's (30 s, hop class), and the summary line names the physics; walk_fwd_mujoco again after."""
    from reflexcore.simulator import simulate

    server, app = tuner
    p = load_preset("hop_bkw")
    try:
        app.load_preset_name("hop_bkw")
        wait_for(lambda: app.final and app.rollout is not None and app.state.name == "hop_bkw", 120, "hop_bkw's run")
        ref = simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=p.physics)
        assert not ref.fell and not app.rollout.fell
        assert np.allclose(app.rollout.coords[-1], ref.coords[-1], rtol=0, atol=1e-9)
        assert "hop" in app.full.text, app.full.text
        assert "implicit limits" in app.summary_markdown()
    finally:
        app.load_preset_name("walk_fwd_mujoco")


def test_the_joint_limits_are_chosen_from_the_page_undoably_and_exported(tuner, client):
    """The Joint limits dropdown: 'implicit' is refused on walk_fwd_mujoco (MuJoCo's contact) and a value outside
    the choices anywhere, both changing nothing; on hop_bkw 'explicit' re-simulates on the explicit limits, and the
    page's run is reflexcore's (a fall, where hop_bkw hops 30 s); the change is a diff from the preset, exported
    with it, and undone back to the 30 s hop."""
    import dataclasses

    from reflexcore.preset import loads_preset
    from reflexcore.simulator import simulate

    server, app = tuner
    uuid = app.panels.limits_dd._impl.uuid
    wait_for(lambda: app.final, 60, "the full run")
    gen0 = app.state.generation
    notes, notify = [], app.notify
    app.notify = lambda c, title, text: (notes.append(text), notify(c, title, text))
    client.send(raw_update(uuid, {"value": "implicit"}))
    wait_for(lambda: any("needs the Hunt-Crossley contact" in t for t in notes), what="the refusal on MuJoCo's contact")
    wait_for(lambda: app.panels.limits_dd.value == "explicit", what="the dropdown put back")
    assert app.state.limits == "explicit" and app.state.generation == gen0 and not app.state.dirty
    p = load_preset("hop_bkw")
    try:
        app.load_preset_name("hop_bkw")
        wait_for(lambda: app.final and app.rollout is not None and app.state.name == "hop_bkw", 120, "hop_bkw's run")
        assert app.panels.limits_dd.value == "implicit" and not app.rollout.fell
        n = len(refusals_of(app, client.id))
        client.send(raw_update(uuid, {"value": "semi-implicit"}))
        wait_for(lambda: len(refusals_of(app, client.id)) > n, what="the refusal of an unknown value")
        assert app.state.limits == "implicit"
        client.send(raw_update(uuid, {"value": "explicit"}))
        wait_for(lambda: app.state.limits == "explicit", what="the limits on the server")
        wait_for(lambda: app.final and app.rollout is not None and app.rollout.fell, 120, "the explicit-limits run")
        ref = simulate(p.params, p.qpos_si(), p.qvel_si(), 30.0, physics=dataclasses.replace(p.physics, limits="explicit"))
        assert ref.fell and float(app.rollout.t_sim) == pytest.approx(float(ref.t_sim), abs=1e-9)
        assert "implicit limits" not in app.summary_markdown()
        assert app.state.diff().physics == ["limits"] and "physics (limits)" in app.state.dirty_text()
        out = loads_preset(app.state.export_text("hop_bkw_explicit"))
        assert out.physics.limits == "explicit" and "physics.limits" in out.meta["changed"]
        app.undo()
        wait_for(lambda: app.final and app.rollout is not None and not app.rollout.fell, 120, "the undone 30 s hop")
        assert app.state.limits == "implicit" and app.panels.limits_dd.value == "implicit" and not app.state.dirty
    finally:
        app.notify = notify
        app.load_preset_name("walk_fwd_mujoco")
