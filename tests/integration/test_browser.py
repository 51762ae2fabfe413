"""The browser tuner end to end in a real headless Chromium: page load, 71 bounded sliders, slider ->
parameter -> preview, preset switch (asked first with unsaved changes), initial-state restart,
play/pause, invalid websocket values, import/export, several tabs, optimisation, Rerun, slider names
and keys, camera views and screenshot, time step, timeline scrubber, push, any-channel plots, changes, undo/redo
and objective. Screenshots go to artifacts/screenshots/; those for the docs to docs/screenshots/."""
from __future__ import annotations

import asyncio
import operator
import re
import time
from pathlib import Path

import numpy as np
import pytest

from reflexcore import pathway
from reflexcore.preset import dumps_preset, load_preset
from ui_client import wait_for

pytestmark = pytest.mark.browser




@pytest.fixture(scope="module")
def presets_dir(tmp_path_factory) -> Path:
    """walk_fwd_mujoco plus a second preset (walk_alt) that differs in parameters and initial state."""
    d = tmp_path_factory.mktemp("presets")
    p = load_preset("walk_fwd_mujoco")
    (d / "walk_fwd_mujoco.toml").write_text(dumps_preset(p))
    alt = dumps_preset(p).replace('name = "walk_fwd_mujoco"', 'name = "walk_alt"').replace(
        '"c.GLU" = ', '"c.GLU" = 0.3 #').replace("knee_angle_r = -22.57007", "knee_angle_r = -30.0")
    (d / "walk_alt.toml").write_text(alt)
    return d


@pytest.fixture(scope="module")
def tuner(presets_dir, tmp_path_factory):
    """The tuner on an in-process server at 127.0.0.1:<free port>, as `reflexgait serve` starts it."""
    from app.ui.server import serve

    server, app = serve(host="127.0.0.1", port=0, preset="walk_fwd_mujoco", presets_dir=presets_dir,
                        workdir=tmp_path_factory.mktemp("work"))
    app.notes = []
    app.refusals = []
    inner = app.guard.on_refuse
    app.guard.on_refuse = lambda cid, text: (app.refusals.append((cid, text)), inner(cid, text))
    orig = app.notify

    def spy(client, title, body, color="red"):
        app.notes.append((None if client is None else client.client_id, title, body))
        orig(client, title, body, color)
    app.notify = spy
    yield server, app
    app.close()
    server.stop()


@pytest.fixture(scope="module")
def page(browser, tuner):
    server, app = tuner
    ctx = browser.new_context(viewport={"width": 1400, "height": 900}, accept_downloads=True)
    pg = ctx.new_page()
    pg.goto(f"http://127.0.0.1:{server.get_port()}")
    pg.wait_for_selector('[role="slider"]', timeout=30000)
    wait_for(lambda: server.get_clients(), what="the page to connect")
    try:  # viser's "software WebGL" warning (headless, no GPU) would hide our notifications
        pg.locator(".mantine-Notification-root").filter(has_text="Software WebGL").locator("button").click(
            timeout=5000)
    except Exception:  # noqa: BLE001 - not shown on every setup
        pass
    yield pg
    ctx.close()


@pytest.fixture()
def fresh(tuner):
    """Start each test from walk_fwd_mujoco, paused at t = 0, with its preview computed."""
    server, app = tuner
    with app.lock:
        app.load_preset_name("walk_fwd_mujoco")
        app.playback.reset()
        app.playback.set_speed(1.0)
        app.panels.speed.value = 1.0
    wait_for(lambda: app.preview is not None, 30, "the preview")
    app.notes.clear()
    return app


def slider_input(page, app, name: str):
    """The number input beside a parameter's slider (the slider root carries the handle's uuid as id)."""
    uuid = app.panels.sliders[name]._impl.uuid
    return page.locator(f'[id="{uuid}"]').locator("xpath=..").locator("input.mantine-NumberInput-input")


def slider_thumb(page, app, name: str):
    return page.locator(f'[id="{app.panels.sliders[name]._impl.uuid}"] [role="slider"]')


DOCS_SHOTS = Path(__file__).resolve().parents[2] / "docs" / "screenshots"


def docs_shot(page, name: str) -> Path:
    """A screenshot for docs/screenshots/ (the page at 1400x900, reduced to 256 colours: small PNGs)."""
    from PIL import Image

    DOCS_SHOTS.mkdir(parents=True, exist_ok=True)
    path = DOCS_SHOTS / f"{name}.png"
    close = page.locator(".mantine-Notification-root").filter(has_text="Software WebGL").locator("button")
    if close.count():
        close.first.click()
        time.sleep(0.5)
    raw = path.with_suffix(".raw.png")
    page.screenshot(path=str(raw))
    Image.open(raw).convert("RGB").quantize(256).save(path, optimize=True)
    raw.unlink()
    return path


def open_tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()


def _folder_head(page, title: str):
    """A GUI folder's label (the clickable bar) by its title, or the start of it."""
    return page.get_by_text(title, exact=title == "View").first


def _is_open(head) -> bool:
    """A viser folder shows a chevron up while open, down while closed (the React state, not the
    animation): a test can set a folder's state whatever an earlier, failed test left."""
    return head.locator("svg.tabler-icon-chevron-up").count() > 0


def wait_still(read, what: str, every: float = 0.1, same=operator.eq, timeout: float = 10.0) -> None:
    """Until read() gives the same value (by `same`) in three looks `every` s apart: a folder's animation or the
    camera's smoothing has ended, so a click lands where the element is, on a slow machine too."""
    seen = []

    def still():
        seen.append(read())
        time.sleep(every)
        return len(seen) >= 3 and same(seen[-1], seen[-2]) and same(seen[-2], seen[-3])
    wait_for(still, timeout, f"{what} to stop moving", interval=0.0)


def set_folder(page, title: str, opened: bool) -> None:
    """Open (or close) a GUI folder by its title, whatever its state, and wait for its animation."""
    head = _folder_head(page, title)
    head.scroll_into_view_if_needed()
    if _is_open(head) != opened:
        head.click()
        wait_for(lambda: _is_open(head) == opened, 10, f"the folder {title!r} to {'open' if opened else 'close'}")
    body = head.locator("xpath=following-sibling::*[1]")
    wait_still(lambda: body.bounding_box() if body.count() else None, f"the folder {title!r}")


def expand(page, title: str) -> None:
    set_folder(page, title, True)


def collapse(page, title: str) -> None:
    set_folder(page, title, False)


def type_number(loc, value) -> None:
    loc.scroll_into_view_if_needed()
    loc.click()
    loc.fill(str(value))
    loc.press("Enter")
    loc.blur()


def test_page_loads_with_71_bounded_sliders(page, tuner, fresh, screenshots_dir):
    server, app = tuner
    open_tab(page, "Tune")
    assert len(app.panels.sliders) == 71
    uuids = {p.name: app.panels.sliders[p.name]._impl.uuid for p in pathway.PARAMS}
    found = page.evaluate("""(uuids) => Object.fromEntries(Object.entries(uuids).map(([n, u]) => {
        const t = document.querySelectorAll(`[id="${u}"] [role="slider"]`);
        return [n, [t.length, t.length ? t[0].getAttribute("aria-valuemin") : null,
                    t.length ? t[0].getAttribute("aria-valuemax") : null]]; }))""", uuids)
    for p in pathway.PARAMS:
        n, lo, hi = found[p.name]
        assert n == 1, p.name
        assert (float(lo), float(hi)) == (p.lower, p.upper), p.name
    # all parameter sliders plus the playback speed and time sliders, nothing else
    assert page.locator('[role="slider"]').count() == 73
    wait_for(lambda: "Preview" in page.locator("body").inner_text(), what="the preview summary on the page")
    body = page.locator("body").inner_text()
    # the preview summary is the server's own text for the loaded preset's run
    assert re.search(r"Preview \(10 s\): (falls at t = |simulation diverged|walks at|runs at|hops at|stands|moves irregularly|survives)", body)
    assert "matches preset" in body
    assert f"Physics: {app.state.preset.physics.label}" in body   # the physics the preset was found on
    time.sleep(0.5)
    page.screenshot(path=str(screenshots_dir / "01_loaded.png"))


def test_slider_edit_changes_parameter_and_preview(page, tuner, fresh, screenshots_dir):
    server, app = tuner
    open_tab(page, "Tune")
    expand(page, "SOL · soleus")
    gen0, preview0 = app.state.generation, app.preview
    t0 = time.perf_counter()
    type_number(slider_input(page, app, "kF.SOL.SOL"), 1.7)
    wait_for(lambda: app.state.value("kF.SOL.SOL") == 1.7, what="the server parameter")
    assert app.state.generation > gen0
    wait_for(lambda: app.preview is not None and app.preview is not preview0, 30, "a new preview")
    latency = time.perf_counter() - t0
    print(f"\n[latency] value received -> preview summary: {app.preview_wall_s:.2f} s on the server "
          f"(incl. debounce); typing in headless Chromium -> preview: {latency:.2f} s")
    assert app.preview_wall_s < 2.0
    wait_for(lambda: float(slider_thumb(page, app, "kF.SOL.SOL").get_attribute("aria-valuenow")) == 1.7,
             what="the slider to move")
    wait_for(lambda: "modified from" in page.locator("body").inner_text(), what="the dirty marker")
    assert app.state.diff().params == ["kF.SOL.SOL"]
    page.screenshot(path=str(screenshots_dir / "02_slider_edit.png"))
    # reset one muscle from the page
    page.get_by_role("button", name="Reset SOL").click()
    wait_for(lambda: not app.state.dirty, what="reset SOL")
    wait_for(lambda: "matches preset" in page.locator("body").inner_text(), what="the clean marker")
    collapse(page, "SOL · soleus")


def test_switching_presets_resets(page, tuner, fresh, screenshots_dir):
    server, app = tuner
    open_tab(page, "Tune")
    app.set_param("kF.VAS.VAS", 0.9)  # a modification that the switch must drop, once confirmed
    page.get_by_label("Preset").first.click()
    page.get_by_role("option", name="walk_alt").click()
    keep = page.get_by_role("button", name="Keep editing")
    keep.wait_for(timeout=20000)  # asked first: nothing changed yet
    assert app.state.preset.name == "walk_fwd_mujoco" and app.state.value("kF.VAS.VAS") == 0.9
    assert "would be lost by loading walk_alt" in page.locator("body").inner_text()
    docs_shot(page, "unsaved_changes_asked")
    keep.click()
    wait_for(lambda: keep.count() == 0 or not keep.is_visible(), what="the question to go")
    assert app.state.preset.name == "walk_fwd_mujoco" and app.state.value("kF.VAS.VAS") == 0.9
    page.get_by_label("Preset").first.click()
    page.get_by_role("option", name="walk_alt").click()
    page.get_by_role("button", name="Discard changes and load walk_alt").click()
    wait_for(lambda: app.state.preset.name == "walk_alt", what="walk_alt loaded")
    alt = load_preset(presets_dir_of(app) / "walk_alt.toml")
    assert np.array_equal(app.state.params, alt.params) and not app.state.dirty
    assert app.state.positions["knee_angle_r"] == -30.0
    wait_for(lambda: float(slider_thumb(page, app, "c.GLU").get_attribute("aria-valuenow")) == 0.3,
             what="the c.GLU slider to show walk_alt's value")
    wait_for(lambda: "matches preset walk_alt" in page.locator("body").inner_text(), what="marker")
    page.screenshot(path=str(screenshots_dir / "03_preset_switched.png"))
    page.get_by_label("Preset").first.click()
    page.get_by_role("option", name="walk_fwd_mujoco").click()
    wait_for(lambda: app.state.preset.name == "walk_fwd_mujoco", what="walk_fwd_mujoco back")


def test_choosing_the_loaded_preset_again_resets_to_it(page, tuner, fresh):
    """With unsaved changes the dropdown reads 'walk_fwd_mujoco (modified)'; choosing walk_fwd_mujoco resets
    parameters, initial state and objective to the preset, without asking (Undo brings them back)."""
    server, app = tuner
    open_tab(page, "Tune")
    base = load_preset(presets_dir_of(app) / "walk_fwd_mujoco.toml")
    with app.lock:
        app.set_param("kF.VAS.VAS", 0.9)
        app.set_position("knee_angle_r", -35.0)
        app.set_objective("t_max", 12.0)
    dd = page.get_by_label("Preset").first
    wait_for(lambda: dd.input_value() == "walk_fwd_mujoco (modified)", what="the dropdown to say modified")
    dd.click()
    page.get_by_role("option", name="walk_fwd_mujoco", exact=True).click()
    wait_for(lambda: not app.state.dirty, what="the reset to walk_fwd_mujoco")
    assert app.state.preset.name == "walk_fwd_mujoco" and np.array_equal(app.state.params, base.params)
    assert app.state.positions == base.init_positions and app.state.objective == base.objective
    wait_for(lambda: dd.input_value() == "walk_fwd_mujoco", what="the dropdown to show walk_fwd_mujoco")
    assert not page.get_by_role("button", name="Keep editing").is_visible()  # nothing was asked
    wait_for(lambda: "matches preset walk_fwd_mujoco" in page.locator("body").inner_text(), what="the clean marker")
    page.get_by_role("button", name="Undo", exact=True).click()
    wait_for(lambda: app.state.value("kF.VAS.VAS") == 0.9, what="undo of the reset")
    assert app.state.positions["knee_angle_r"] == -35.0 and app.state.objective.t_max == 12.0


def presets_dir_of(app) -> Path:
    return app.library.folder


def test_initial_angle_edit_restarts(page, tuner, fresh):
    server, app = tuner
    open_tab(page, "Tune")
    with app.lock:
        app.playback.t = 0.5
    gen0 = app.state.generation
    expand(page, "Initial state")
    type_number(page.get_by_label("knee_angle_r [deg]"), -35.5)
    wait_for(lambda: app.state.positions["knee_angle_r"] == -35.5, what="the initial angle on the server")
    assert app.state.generation > gen0 and app.playback.t < 0.5
    snap = app.state.snapshot()
    assert snap.coords[4] == pytest.approx(np.radians(-35.5))
    wait_for(lambda: app.preview is not None, 30, "the restarted preview")
    assert "1 initial value" in app.state.dirty_text()
    collapse(page, "Initial state")


def test_time_step_chosen_in_the_page(page, tuner, fresh):
    """The Preset folder's Time step in the real page: 0.5 ms re-simulates at that step (the run's own record
    says so) and the page's summary names it; 1 ms brings the default back."""
    server, app = tuner
    open_tab(page, "Tune")
    try:
        page.get_by_label("Time step").first.click()
        page.get_by_role("option", name="0.5 ms", exact=True).click()
        wait_for(lambda: app.state.timestep == 0.0005, what="the step on the server")
        wait_for(lambda: app.final and app.rollout is not None and app.rollout.timestep == 0.0005, 120, "the 0.5 ms run")
        wait_for(lambda: "time step 0.5 ms" in page.locator("body").inner_text(), what="the step in the page's summary")
        page.get_by_label("Time step").first.click()
        page.get_by_role("option", name="1 ms", exact=True).click()
        wait_for(lambda: app.state.timestep == 0.001, what="the step back to 1 ms")
        wait_for(lambda: app.final and app.rollout is not None and app.rollout.timestep == 0.001, 120, "the 1 ms run")
    finally:
        app.set_timestep("1 ms")  # the next tests run at the default step whatever happened here


def test_play_pause_and_fall_stops_playback(page, tuner, fresh, screenshots_dir):
    server, app = tuner
    wait_for(lambda: app.final, 30, "the full run")
    # slow motion so that we can pause before the end of the run
    slider_num = page.locator(f'[id="{app.panels.speed._impl.uuid}"]').locator("xpath=..").locator(
        "input.mantine-NumberInput-input")
    type_number(slider_num, 0.1)
    wait_for(lambda: app.playback.speed == pytest.approx(0.1), what="speed 0.1x")
    page.get_by_role("button", name="Play", exact=True).click()
    wait_for(lambda: app.playback.t > 0.02, what="time to advance")
    page.get_by_role("button", name="Pause", exact=True).click()
    wait_for(lambda: not app.playback.playing, what="pause")
    t_paused = app.playback.t
    time.sleep(0.4)
    assert app.playback.t == t_paused and t_paused > 0
    page.get_by_role("button", name="Step", exact=True).click()
    wait_for(lambda: app.playback.t == pytest.approx(t_paused + 0.01), 10, "a single step")
    assert not app.playback.playing
    page.get_by_role("button", name="Play", exact=True).click()
    wait_for(lambda: app.playback.playing, what="play again")
    rates = []
    with app.lock:
        app.playback.t = 0.0  # room for 8 s of playback at 0.1x before the run's end
    for _ in range(3):  # the machine is shared: take the best of three 2 s windows
        f0, t0 = app.frames, time.perf_counter()
        time.sleep(2.0)
        rates.append((app.frames - f0) / (time.perf_counter() - t0))
        if rates[-1] >= 30:
            break
    server_fps = max(rates)
    raf = page.evaluate("""() => new Promise(r => { let n = 0; const t0 = performance.now();
        function f() { n++; if (performance.now() - t0 < 1500) requestAnimationFrame(f);
        else r(n * 1000 / (performance.now() - t0)); } requestAnimationFrame(f); })""")
    print(f"\n[fps] server scene updates {', '.join(f'{r:.1f}' for r in rates)}/s, "
          f"browser requestAnimationFrame {raf:.1f}/s (headless, software WebGL)")
    assert server_fps > 0   # playback advances the scene (its rate is reported, not asserted: a shared machine)
    wait_for(lambda: re.search(r"t = 0\.[0-9][1-9] s", page.locator("body").inner_text()), what="time readout")
    page.screenshot(path=str(screenshots_dir / "04_playing.png"))
    # play to the end: the starting mean falls, playback stops with a message
    type_number(slider_num, 4)
    wait_for(lambda: app.playback.speed == 4.0, what="speed 4x")
    page.get_by_role("button", name="Reset", exact=True).click()
    wait_for(lambda: app.playback.t == 0.0 and not app.playback.playing, what="reset")
    page.get_by_role("button", name="Play", exact=True).click()
    if app.rollout.status in ("fell", "diverged"):
        wait_for(lambda: not app.playback.playing and "at t =" in app.playback.message, 30, "the stop at the fall")
        assert app.playback.t == pytest.approx(app.rollout.time[-1])
        wait_for(lambda: app.playback.message in page.locator("body").inner_text(), 30, "the fall message")
        page.screenshot(path=str(screenshots_dir / "05_fell.png"))
    page.get_by_role("button", name="Reset", exact=True).click()
    wait_for(lambda: app.playback.t == 0.0 and not app.playback.playing, what="reset")


def _encode_update(uuid: str, value) -> bytes:
    import msgspec
    from viser import _messages

    return msgspec.msgpack.encode(_messages.GuiUpdateMessage(uuid, {"value": value}).as_serializable_dict())


def test_invalid_websocket_values_refused(page, tuner, fresh, screenshots_dir):
    """Crafted out-of-range values: over a raw websocket (the wire), and through viser's own handler
    for the page's connection (the notification shows in the page)."""
    import msgspec
    import viser
    from viser import _messages
    from websockets.sync.client import connect

    server, app = tuner
    name = "kL.GLU.GLU"  # homonymous length gain: [0, 2]
    before = app.state.value(name)
    params0, gen0 = app.state.params.copy(), app.state.generation
    uuid = app.panels.sliders[name]._impl.uuid
    with connect(f"ws://127.0.0.1:{server.get_port()}", subprotocols=[f"viser-v{viser.__version__}"]) as ws:
        # a browser's first message is its camera; viser registers the client on it
        cam = _messages.ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (0.0, -3.0, 1.0), 1.0, 0.01, 100.0, 600, 800,
                                            (0.0, 0.0, 0.8), (0.0, 0.0, 1.0))
        ws.send(msgspec.msgpack.encode(cam.as_serializable_dict()))
        wait_for(lambda: len(server.get_clients()) >= 2, what="the raw client to connect")
        raw_id = max(server.get_clients())
        crafted = [(uuid, -0.5), (uuid, 5.0), (uuid, float("nan")), (uuid, float("inf")),
                   (app.panels.speed._impl.uuid, 100.0), (app.panels.preset_dd._impl.uuid, "../../etc/passwd"),
                   (app.panels.pos["knee_angle_r"]._impl.uuid, 1e9), (app.panels.opt["popsize"]._impl.uuid, -3)]
        for k, (target, bad) in enumerate(crafted, 1):
            ws.send(_encode_update(target, bad))
            wait_for(lambda: sum(1 for c, t, _ in app.notes if c == raw_id and t == "Value refused") >= k,
                     what=f"the refusal of {bad!r} notified to the sender")
    msgs = [b for c, t, b in app.notes if c == raw_id]
    assert any("kL.GLU.GLU = -0.5 out of range [0, 2]" in m for m in msgs)
    assert any("not finite" in m for m in msgs)
    assert any("playback speed" in m for m in msgs) and any("preset" in m for m in msgs)
    assert app.state.value(name) == before and np.array_equal(app.state.params, params0)
    assert app.state.generation == gen0 and app.playback.speed == 1.0 and app.state.preset.name == "walk_fwd_mujoco"
    assert app.opt_form.popsize == 16 and app.state.positions["knee_angle_r"] == load_preset("walk_fwd_mujoco").init_positions[
        "knee_angle_r"]
    assert app.panels.sliders[name].value == before  # widget put back (for every tab)
    wait_for(lambda: float(slider_thumb(page, app, name).get_attribute("aria-valuenow")) == before,
             what="the page's slider to be put back")
    # The same handler viser runs for the page's own websocket: the notification appears in the page.
    page_id = min(server.get_clients())
    msg = _messages.GuiUpdateMessage(uuid, {"value": 3.5})
    asyncio.run_coroutine_threadsafe(server.gui._handle_gui_updates(page_id, msg), server.gui._event_loop).result(5)
    wait_for(lambda: page.get_by_text("kL.GLU.GLU = 3.5 out of range").count() > 0, what="the notification")
    assert app.state.value(name) == before
    time.sleep(1.5)  # let the notification slide in for the screenshot
    page.screenshot(path=str(screenshots_dir / "06_refused.png"))


def test_import_bad_and_good_preset_export(page, tuner, fresh, tmp_path):
    server, app = tuner
    open_tab(page, "Tune")
    upload = page.locator('input[type="file"]')
    bad = tmp_path / "bad.toml"
    bad.write_text(dumps_preset(load_preset("walk_fwd_mujoco")).replace('"c.TA" = ', '"c.TA" = 7.0 #'))
    params0 = app.state.params.copy()
    upload.set_input_files(str(bad))
    wait_for(lambda: page.get_by_text("c.TA = 7 out of range").count() > 0, what="the import refusal")
    assert np.array_equal(app.state.params, params0) and app.state.preset.name == "walk_fwd_mujoco"
    good = tmp_path / "imported.toml"
    good.write_text(dumps_preset(load_preset("walk_fwd_mujoco")).replace('name = "walk_fwd_mujoco"', 'name = "imported"')
                    .replace('"c.TA" = ', '"c.TA" = -0.5 #'))
    upload.set_input_files(str(good))
    wait_for(lambda: app.state.preset.name == "imported", what="the good import")
    assert app.state.value("c.TA") == -0.5 and "imported" in app.preset_names()
    wait_for(lambda: page.get_by_label("Preset").first.input_value() == "imported", what="the dropdown")
    # an imported file named like a shipped preset does not hide the shipped one
    same = tmp_path / "walk_fwd_mujoco.toml"
    same.write_text(dumps_preset(load_preset("walk_fwd_mujoco")).replace('"c.TA" = ', '"c.TA" = -0.25 #'))
    upload.set_input_files(str(same))
    wait_for(lambda: app.preset_key == "walk_fwd_mujoco (imported)", what="the second import")
    assert app.state.value("c.TA") == -0.25 and "walk_fwd_mujoco" in app.preset_names()
    app.load_preset_name("walk_fwd_mujoco")
    assert app.state.value("c.TA") == load_preset("walk_fwd_mujoco").params[pathway.PARAM_INDEX["c.TA"]]
    app.load_preset_name("imported")
    app.set_param("kF.GAS.GAS", 0.5)
    with page.expect_download() as dl:
        page.get_by_role("button", name="Export preset (.toml)").click()
    out = tmp_path / "exported.toml"
    dl.value.save_as(out)
    ex = load_preset(out)
    assert np.array_equal(ex.params, app.state.params)
    assert ex.params[pathway.PARAM_INDEX["kF.GAS.GAS"]] == 0.5


def test_several_tabs_share_the_simulation(browser, page, tuner, fresh):
    server, app = tuner
    ctx = browser.new_context(viewport={"width": 1200, "height": 900})
    other = ctx.new_page()
    other.goto(f"http://127.0.0.1:{server.get_port()}")
    other.wait_for_selector('[role="slider"]', timeout=30000)
    app.set_param("c.VAS", 0.2)
    wait_for(lambda: float(slider_thumb(other, app, "c.VAS").get_attribute("aria-valuenow")) == 0.2,
             what="the second tab to see the change")
    wait_for(lambda: float(slider_thumb(page, app, "c.VAS").get_attribute("aria-valuenow")) == 0.2,
             what="the first tab to see the change")
    n = len(server.get_clients())
    ctx.close()
    wait_for(lambda: len(server.get_clients()) == n - 1, what="the closed tab to disconnect")
    app.set_param("c.VAS", 0.1)  # the remaining tab and the server carry on
    wait_for(lambda: float(slider_thumb(page, app, "c.VAS").get_attribute("aria-valuenow")) == 0.1,
             what="the first tab to keep working")


def test_plots_tab(page, tuner, fresh, screenshots_dir):
    server, app = tuner
    wait_for(lambda: app.final, 30, "the full run")
    with app.lock:
        app.playback.t = float(app.rollout.time[-1])
    open_tab(page, "Plots")
    time.sleep(1.0)
    assert len(app.panels.plots.act.data[0]) > 10
    page.screenshot(path=str(screenshots_dir / "07_plots.png"))
    open_tab(page, "Tune")


def test_optimisation_runs_and_loads_best(page, tuner, fresh, screenshots_dir):
    server, app = tuner
    open_tab(page, "Optimise")
    type_number(page.get_by_label("Generations"), 2)
    type_number(page.get_by_label("Population"), 4)
    type_number(page.get_by_label("Duration (s)", exact=True), 0.5)
    wait_for(lambda: (app.opt_form.generations, app.opt_form.popsize, app.opt_form.duration) == (2, 4, 0.5),
             what="the optimisation form")
    page.get_by_role("button", name="Start / resume").click()
    wait_for(lambda: app.optimizer.progress.generation >= 1, 240, "a generation")
    wait_for(lambda: re.search(r"generation [12]/2", page.locator("body").inner_text()), 30, "progress text")
    page.screenshot(path=str(screenshots_dir / "08_optimise.png"))
    # while it runs (or right after): the best so far goes into the sliders
    page.get_by_role("button", name="Load best into sliders").click()
    wait_for(lambda: app.state.dirty, 30, "best params in the state")
    bests = [np.asarray(e["best_params"]) for e in app.optimizer.job.history() if e.get("best_params") is not None]
    assert any(np.array_equal(app.state.params, b) for b in bests)
    wait_for(lambda: not app.optimizer.running, 240, "the job to end")
    page.get_by_role("button", name="Load best into sliders").click()
    best = app.optimizer.best_params()
    wait_for(lambda: np.array_equal(app.state.params, best), 30, "the final best in the state")
    i = int(np.argmax(np.abs(best - load_preset("walk_fwd_mujoco").params)))
    wait_for(lambda: abs(app.panels.sliders[pathway.PARAM_NAMES[i]].value - best[i]) < 1e-12, what="sliders")
    wait_for(lambda: abs(float(slider_thumb(page, app, pathway.PARAM_NAMES[i]).get_attribute("aria-valuenow"))
                         - best[i]) < 1e-3, what="the page's slider")
    # Start again with one more generation: resumes from the checkpoint (generations 1-2 kept)
    type_number(page.get_by_label("Generations"), 3)
    wait_for(lambda: app.opt_form.generations == 3, what="3 generations")
    page.get_by_role("button", name="Start / resume").click()
    wait_for(lambda: app.optimizer.progress.generation >= 3, 240, "generation 3")
    assert app.optimizer.progress.history_gen[:3] == [1, 2, 3]
    assert any(e.get("resumed") for e in app.optimizer.job.history())
    wait_for(lambda: not app.optimizer.running, 240, "the job to end")
    page.get_by_role("button", name="Stop", exact=True).click()
    open_tab(page, "Tune")


def test_rerun_download_and_web_viewer(page, tuner, fresh, tmp_path):
    import urllib.request

    server, app = tuner
    wait_for(lambda: app.final, 30, "the full run")
    open_tab(page, "Rerun")
    with page.expect_download() as dl:
        page.get_by_role("button", name="Record to .rrd (download)").click()
    out = tmp_path / "run.rrd"
    dl.value.save_as(out)
    assert out.stat().st_size > 1000 and out.read_bytes()[:4] == b"RRF2"
    page.get_by_role("button", name="Open in Rerun web viewer").click()
    link = wait_for(lambda: re.search(r"\((http://127\.0\.0\.1:\d+/\?url=[^)]+)\)", app.panels.rerun_md.content),
                    30, "the viewer link").group(1)
    assert "rerun%2Bhttp%3A%2F%2F127.0.0.1%3A" in link

    def up():
        try:
            with urllib.request.urlopen(link.split("?")[0], timeout=2) as r:
                return r.status == 200
        except OSError:
            return False
    wait_for(up, 30, "the Rerun web viewer to answer on 127.0.0.1")
    wait_for(lambda: page.get_by_text("Rerun web viewer:").count() > 0, what="the link on the page")
    pgid = app.rerun.pgid
    assert app.rerun.group_alive(pgid)
    app.stop_rerun_web()
    # the `rerun` entry point runs the viewer as a child: stopping must leave none of its group behind
    assert not app.rerun.group_alive(pgid)
    assert not up()
    open_tab(page, "Tune")


def test_the_page_sends_nothing_the_guard_refuses(page, tuner):
    """Everything the real page sent during these tests passed the websocket whitelist."""
    server, app = tuner
    page_id = min(server.get_clients())
    assert not [t for c, t in app.refusals if c == page_id]


def test_sliders_are_named_and_arrow_keys_stay_on_them(page, tuner, fresh):
    """Every slider's accessible name is its label (the parameter name); arrow keys on a focused
    slider move the slider only, while on the 3D view they still turn the camera."""
    server, app = tuner
    open_tab(page, "Tune")
    names = page.evaluate("""() => [...document.querySelectorAll('[role="slider"]')].map(
        t => t.getAttribute("aria-label"))""")
    assert set(p.name for p in pathway.PARAMS) <= set(names) and "Speed (x)" in names and "Time (s)" in names
    expand(page, "SOL · soleus")
    thumb = page.get_by_role("slider", name="kL.SOL.SOL", exact=True)
    thumb.wait_for(timeout=10000)
    assert thumb.count() == 1
    client = server.get_clients()[min(server.get_clients())]
    v0 = app.state.value("kL.SOL.SOL")
    cam0 = np.array(client.camera.position)
    thumb.focus()
    for _ in range(3):
        page.keyboard.press("ArrowRight")
    page.keyboard.down("ArrowLeft")
    time.sleep(0.6)
    page.keyboard.up("ArrowLeft")
    wait_for(lambda: app.state.value("kL.SOL.SOL") != v0, what="the slider to move by keyboard")
    time.sleep(0.8)
    assert np.allclose(client.camera.position, cam0, atol=1e-6)  # the camera did not move
    # the same key on the 3D view does turn the camera (so the check above can fail)
    page.mouse.click(900, 600)
    page.keyboard.down("ArrowLeft")
    time.sleep(0.8)
    page.keyboard.up("ArrowLeft")
    wait_for(lambda: not np.allclose(client.camera.position, cam0, atol=1e-3), what="the camera to turn")
    collapse(page, "SOL · soleus")
    app.reset_all()
    # the turn's smoothing has ended: nothing the page sends later can undo the view
    wait_still(lambda: np.array(client.camera.position), "the camera", every=0.2, same=np.allclose)
    # the camera presets put it back; a screenshot of the 3D view downloads as PNG
    expand(page, "View")
    page.get_by_role("button", name="Front", exact=True).click()
    wait_for(lambda: client.camera.position[0] > 2.0,
             what=lambda: f"the front view (camera at {np.round(client.camera.position, 2)}, notes {app.notes})")
    page.get_by_role("button", name="Side", exact=True).click()
    wait_for(lambda: np.allclose(client.camera.position, (0.4, -2.9, 1.15), atol=1e-3), what="the side view")
    with page.expect_download(timeout=60000) as dl:
        page.get_by_role("button", name="Screenshot of the 3D view (PNG)").click()
    png = dl.value.path().read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    collapse(page, "View")


def muscle_pixels(png: bytes) -> np.ndarray:
    """Mask of the pixels in the activation colour key (blue 0 through purple to red 1): blue or red
    well above green. Bones (beige), contact spheres (grey), ground and text are not; GRF arrows
    (green, orange) are hidden in the test that uses this."""
    import io

    from PIL import Image

    im = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = im[..., 0], im[..., 1], im[..., 2]
    mask = (np.maximum(r, b) - g > 60) & (g < 0.75 * np.maximum(r, b))
    mask[:, -440:] = False   # the control panel over the canvas (blue buttons)
    mask[:170, :330] = False  # a notification's corner (orange bar)
    mask[-120:, :120] = False  # the axes gizmo (red, green, blue)
    return mask


def test_muscles_visible_through_the_bones_and_named_on_click(page, tuner, fresh, screenshots_dir):
    """The bones are see-through meshes (a real transparent material), the 18 muscles tubes in the
    activation colours: they cover many pixels of the 3D view with muscles on, almost none with them
    off; a click on a muscle pixel names that muscle in the page and on the model."""
    import viser

    from reflexcore.names import MUSCLES

    server, app = tuner
    sc = app.scene
    bones = [h for h in sc.body_handles if h.name.endswith("/group1")]
    assert len(bones) == 8 and all(h.opacity is not None and h.opacity < 1.0 for h in bones)
    assert isinstance(sc.muscles.handle, viser.BatchedMeshHandle) and set(sc.muscles.seg_owner) == set(range(18))
    wait_for(lambda: app.final, 120, "the full run")
    app.set_overlay("grf", False)
    client = server.get_clients()[min(server.get_clients())]
    with client.atomic():  # a closer side view than the preset: the legs fill the view
        client.camera.position = (0.3, -1.7, 0.9)
        client.camera.look_at = (0.0, 0.0, 0.7)
        client.camera.up_direction = (0.0, 0.0, 1.0)
    app.seek(5.0)
    canvas = page.locator("canvas").first
    time.sleep(1.5)
    on = muscle_pixels(canvas.screenshot(path=str(screenshots_dir / "muscles_on.png")))
    expand(page, "View")
    page.get_by_label("Muscles").first.click()
    wait_for(lambda: not sc.show_muscles, what="muscles off")
    time.sleep(1.5)
    off = muscle_pixels(canvas.screenshot(path=str(screenshots_dir / "muscles_off.png")))
    print(f"\n[muscles] activation-coloured pixels in the 3D view: {int(on.sum())} with muscles on, "
          f"{int(off.sum())} off")
    assert on.sum() > 1500 and off.sum() < on.sum() / 20
    page.get_by_label("Muscles").first.click()
    wait_for(lambda: sc.show_muscles, what="muscles on")
    time.sleep(1.5)
    # click the middle of a muscle: a pixel whose 5x5 neighbourhood is all muscle colour
    m = muscle_pixels(canvas.screenshot())
    core = m.copy()
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            core &= np.roll(np.roll(m, dy, 0), dx, 1)
    ys, xs = np.nonzero(core)
    assert len(ys), "no muscle wide enough to click"
    k = len(ys) // 2
    box = canvas.bounding_box()
    page.mouse.click(box["x"] + float(xs[k]), box["y"] + float(ys[k]))
    wait_for(lambda: sc.muscles.selected is not None, what="a muscle picked by the click")
    name = MUSCLES[sc.muscles.selected]
    wait_for(lambda: f"Muscle: {name}" in page.locator("body").inner_text(), what="the muscle's name in the page")
    assert sc.muscles.label.visible and sc.muscles.label.text.startswith(name)
    time.sleep(1.0)
    docs_shot(page, "muscles_visible")
    collapse(page, "View")
    app.set_overlay("grf", True)
    sc.muscles.select(None)
    app.set_camera(client, "Side")


def _time_input(page, app):
    return page.locator(f'[id="{app.panels.time_slider._impl.uuid}"]').locator("xpath=..").locator(
        "input.mantine-NumberInput-input")


def test_timeline_scrubber_moves_pose_plots_and_metrics(page, tuner, fresh):
    server, app = tuner
    wait_for(lambda: app.final, 60, "the full run")
    open_tab(page, "Plots")
    type_number(_time_input(page, app), 3.5)
    wait_for(lambda: app.playback.t == pytest.approx(3.5), what="the seek")
    assert not app.playback.playing
    wait_for(lambda: "t = 3.50 s" in page.locator("body").inner_text(), what="the time readout")
    wait_for(lambda: "| time | 3.50 s |" in app.panels.metrics_md.content, what="metrics at 3.5 s")
    wait_for(lambda: len(app.panels.plots.act.data[0]) and app.panels.plots.act.data[0][-1] == pytest.approx(3.5, abs=0.011),
             what="the plots to end at 3.5 s")
    i = int(np.searchsorted(app.rollout.time, 3.5))
    dist = app.rollout.com[i, 0] - app.rollout.com[0, 0]
    assert f"| distance (COM) | {dist:.2f} m |" in app.panels.metrics_md.content
    page.get_by_role("button", name="Back", exact=True).click()
    wait_for(lambda: app.playback.t == pytest.approx(3.49), what="one sample back")
    page.get_by_role("button", name="Step", exact=True).click()
    wait_for(lambda: app.playback.t == pytest.approx(3.5), what="one sample forward")
    open_tab(page, "Plots")
    time.sleep(1.0)
    docs_shot(page, "timeline_scrubbed")
    # a time not simulated yet is refused with a one-line reason, the clock stays
    app.notes.clear()
    assert not app.handle_input(None, app.seek, 1e9)
    assert app.playback.t == pytest.approx(3.5)
    # a run that does not fall: jumping to the fall is refused
    if app.rollout.status == "done":
        page.get_by_role("button", name="Jump to the fall").click()
        wait_for(lambda: any("does not fall" in b for _, _, b in app.notes), what="the refusal")
    open_tab(page, "Tune")


def test_push_from_the_page(page, tuner, fresh):
    """A push set in the page re-simulates the run; the summary says whether it recovers."""
    server, app = tuner
    wait_for(lambda: app.final, 60, "the full run")
    open_tab(page, "Push")
    type_number(page.get_by_label("Force (N)"), 400)
    type_number(page.get_by_label("Start (s)"), 1.5)
    wait_for(lambda: app.push_form["force"] == 400.0 and app.push_form["start"] == 1.5, what="the push form")
    gen0 = app.state.generation
    page.get_by_role("button", name="Push at the start time").click()
    wait_for(lambda: app.state.push is not None and app.state.generation > gen0, what="the push applied")
    assert app.state.push.force == 400.0 and app.state.push.body == "torso"
    wait_for(lambda: app.final and app.full is not None and app.full.push_result is not None, 120, "the pushed run")
    assert app.full.push_result["fell"] and app.full.push_result["t_fall"] > 1.5
    wait_for(lambda: "Falls at t =" in page.locator("body").inner_text(), what="the push result on the page")
    assert "400 N on the torso at 0 deg, t = 1.5 to 1.7 s" in page.locator("body").inner_text()
    # jump to the fall: the pose there, the message of the fall
    page.get_by_role("button", name="Jump to the fall").click()
    wait_for(lambda: app.playback.t == pytest.approx(app.rollout.t_sim), what="the jump to the fall")
    assert f"t = {app.rollout.t_sim:.2f} s" in page.locator("body").inner_text()  # the summary's fall time
    wait_for(lambda: "Fell at t =" in page.locator("body").inner_text(), what="the fall message")
    time.sleep(1.0)
    docs_shot(page, "push_fell")
    # a small push: the gait goes on, and the page says after how many strides it is back
    type_number(page.get_by_label("Force (N)"), 20)
    type_number(page.get_by_label("Direction (deg)"), 180)
    type_number(page.get_by_label("Push duration (s)"), 0.1)
    wait_for(lambda: app.push_form["force"] == 20.0 and app.push_form["duration"] == 0.1, what="the form")
    page.get_by_role("button", name="Push at the start time").click()
    wait_for(lambda: app.state.push is not None and app.state.push.force == 20.0, what="the small push")
    wait_for(lambda: app.final and app.full is not None and app.full.push_result is not None, 120, "the pushed run")
    res = app.full.push_result
    if res["fell"]:  # walk_fwd_mujoco is fragile: 15 N for 0.1 s on the torso already makes it fall 26 s later
        want = f"Falls at t = {res['t_fall']:.2f} s, {res['after_push_s']:.2f} s after the push started."
    else:
        want = "Recovers" if res["recovery_strides"] is not None else "Survives the push"
    wait_for(lambda: want in page.locator("body").inner_text(), what="the push result text")
    docs_shot(page, "push_small")
    page.get_by_role("button", name="Remove the push").click()
    wait_for(lambda: app.state.push is None, what="the push removed")
    open_tab(page, "Tune")


def test_plot_any_channel(page, tuner, fresh):
    """Pick a signal and a muscle/joint in the page: the chart shows the record's values (both legs,
    told apart by colour and dash), over the chosen window, at a readable size in a 1400x900 page."""
    from reflexcore.names import MUSCLES

    server, app = tuner
    wait_for(lambda: app.final, 60, "the full run")
    open_tab(page, "Plots")
    type_number(page.get_by_label("Window (s)"), 3)
    wait_for(lambda: app.panels.plots.window_s == 3.0, what="the window")
    page.get_by_label("Signal").first.click()
    page.get_by_role("option", name="force", exact=True).click()
    wait_for(lambda: app.panels.plots.channel[0][0] == "force", what="the signal")
    page.get_by_label("Which").first.click()
    page.get_by_role("option", name="GAS", exact=True).click()
    wait_for(lambda: app.panels.plots.channel[0] == ["force", "GAS"], what="the muscle")
    app.seek(6.0)
    plot = app.panels.plots.channel_plots[0]
    wait_for(lambda: len(plot.data[0]) and plot.data[0][-1] == pytest.approx(6.0, abs=0.011), what="the chart at 6 s")
    t, right, left = plot.data
    assert t[0] == pytest.approx(3.0, abs=0.011)
    i = np.searchsorted(app.rollout.time, t)
    assert np.allclose(right, app.rollout.force[i, MUSCLES.index("gastroc_r")])
    assert np.allclose(left, app.rollout.force[i, MUSCLES.index("gastroc_l")])
    assert [s["stroke"] for s in plot.series[1:]] == ["#1f77b4", "#e6550d"]
    assert "force · GAS (F/F_max)" == plot.title
    # readable: each chart at least 340 x 250 px in a 1400 x 900 page
    sizes = page.evaluate("""() => [...document.querySelectorAll('.uplot canvas')].map(c => {
        const r = c.getBoundingClientRect(); return [r.width, r.height]; }).filter(s => s[0] > 0)""")
    assert sizes and all(w >= 340 and h >= 250 for w, h in sizes), sizes
    page.locator(".uplot").nth(0).scroll_into_view_if_needed()
    page.mouse.wheel(0, 0)
    page.evaluate("() => document.querySelectorAll('.uplot')[0].scrollIntoView({block: 'start'})")
    time.sleep(1.0)
    docs_shot(page, "plots_any_channel")
    # A/B: pin this run, change a parameter, both drawn
    page.get_by_role("button", name="Pin this run as B (compare)").click()
    wait_for(lambda: "B (pinned, walk_fwd_mujoco)" in page.locator("body").inner_text(), what="B pinned")
    pinned = app.rollout
    app.set_param("c.GAS", 0.2)
    # the new run's own final record, not the pinned run's (app.final is still True until the restart)
    wait_for(lambda: app.final and app.rollout is not pinned and len(plot.series) == 5, 60, "the A/B chart")
    t_seek = app.seek(min(2.5, app._recorded_end()))  # the restart rewound playback to t = 0: show both up to here
    # the chart drawn for the new run at t_seek, not the pin-time chart still shown until the redraw
    wait_for(lambda: len(plot.data) == 5 and len(plot.data[0]) > 10
             and plot.data[0][-1] == pytest.approx(t_seek, abs=0.011), what="A and B data")
    t, a_right, _, b_right, _ = plot.data
    gas_r = MUSCLES.index("gastroc_r")
    assert np.allclose(a_right, app.rollout.force[np.searchsorted(app.rollout.time, t), gas_r])
    assert np.allclose(b_right, np.interp(t, pinned.time, pinned.force[:, gas_r]), equal_nan=True)
    assert not np.allclose(a_right, b_right, equal_nan=True)
    page.get_by_role("button", name="Remove B").click()
    wait_for(lambda: len(plot.series) == 3 and "B (pinned" not in page.locator("body").inner_text(), what="B removed")
    app.reset_all()
    app.panels.plots.set_channel(0, "signal", "activation")
    app.panels.plots.set_channel(0, "which", "SOL")
    open_tab(page, "Tune")


def test_changes_undo_redo_and_objective_in_the_page(page, tuner, fresh):
    server, app = tuner
    open_tab(page, "Tune")
    expand(page, "GLU · gluteus")
    type_number(slider_input(page, app, "c.GLU"), 0.33)
    wait_for(lambda: app.state.value("c.GLU") == 0.33, what="the edit")
    expand(page, "Changes from the preset")
    wait_for(lambda: "| c.GLU |" in app.panels.changes_md.content, what="the change listed")
    wait_for(lambda: "c.GLU" in page.locator("body").inner_text() and "0.33" in page.locator("body").inner_text(),
             what="the change list on the page")
    # objective: t_max 12 s, and the Optimise tab warns that its 10 s duration is shorter
    expand(page, "Objective")
    type_number(page.get_by_label("t_max (s)"), 12)
    wait_for(lambda: app.state.objective.t_max == 12.0, what="the objective edit")
    wait_for(lambda: app.final and app.full is not None and app.full.horizon == 12.0, 60, "the 12 s run")
    assert "objective.t_max" in app.panels.changes_md.content
    docs_shot(page, "changes_and_objective")
    open_tab(page, "Optimise")
    type_number(page.get_by_label("Duration (s)", exact=True), 5)
    wait_for(lambda: "shorter than the objective's t_max (12 s)" in page.locator("body").inner_text(), what="warning")
    type_number(page.get_by_label("Duration (s)", exact=True), 10)
    open_tab(page, "Tune")
    page.get_by_role("button", name="Undo", exact=True).click()
    wait_for(lambda: app.state.objective.t_max == 30.0, what="undo of t_max")
    page.get_by_role("button", name="Undo", exact=True).click()
    wait_for(lambda: app.state.value("c.GLU") != 0.33 and not app.state.dirty, what="undo of c.GLU")
    wait_for(lambda: float(slider_thumb(page, app, "c.GLU").get_attribute("aria-valuenow")) == app.state.value("c.GLU"),
             what="the slider to follow the undo")
    page.get_by_role("button", name="Redo", exact=True).click()
    wait_for(lambda: app.state.value("c.GLU") == 0.33, what="redo")
    collapse(page, "Objective")
    collapse(page, "Changes from the preset")
    collapse(page, "GLU · gluteus")
    app.reset_all()


def test_gait_cycle_chart_and_robustness(page, tuner, fresh):
    """The mean cycle against the human curves with R (the numbers of reflexcore.summary), the
    largest push the gait survives, found in the background, and how the run lasts at 11 time steps."""
    server, app = tuner
    wait_for(lambda: app.final and app.panels.cycle.data is not None, 90, "the full run's cycle chart")
    open_tab(page, "Plots")
    expand(page, "Gait cycle vs human")
    page.get_by_label("Curve").first.click()
    page.get_by_role("option", name="hip", exact=True).click()
    wait_for(lambda: app.panels.cycle.curve == "hip", what="the hip curve")
    R = app.full.data["R_hip"]
    wait_for(lambda: f"R = {R:.2f}" in page.locator("body").inner_text(), what="R on the page")
    page.evaluate("() => [...document.querySelectorAll('.uplot')].pop().scrollIntoView({block: 'center'})")
    time.sleep(1.0)
    docs_shot(page, "gait_cycle_vs_human")
    collapse(page, "Gait cycle vs human")
    open_tab(page, "Push")
    page.get_by_role("button", name="Find the largest push it survives").click()
    wait_for(lambda: app.robustness is not None and app.robustness.done, 400, "the bisection")
    res = app.robustness
    assert set(res.survived) == {"forward", "backward"}
    for k in ("forward", "backward"):
        assert res.fell[k] is None or res.fell[k] - res.survived[k] <= 5.0 + 1e-9
    wait_for(lambda: "Largest push survived" in page.locator("body").inner_text(), what="the readout")
    page.get_by_text("Largest push survived").scroll_into_view_if_needed()
    time.sleep(0.5)
    docs_shot(page, "robustness")
    page.get_by_role("button", name="Check it at 11 time steps (1 to 0.5 ms)").click()
    wait_for(lambda: app.step_check is not None and app.step_check.done, 400, "the time-step check")
    chk = app.step_check
    assert len(chk.steps) == 11 and not chk.fell[0]  # walk_fwd_mujoco walks its 1 ms run
    lasting = f"lasts at {chk.fell.count(False)} of 11"
    wait_for(lambda: lasting in page.locator("body").inner_text(), what="the time-step readout")
    page.locator("p", has_text=lasting).first.scroll_into_view_if_needed()
    time.sleep(0.5)
    docs_shot(page, "time_steps")
    open_tab(page, "Tune")
