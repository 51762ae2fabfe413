"""evaluate_batch from several threads at once (two chunks on one Dask worker): each call gets its
own simulators, so results equal those of the calls made one after the other."""
from __future__ import annotations

import threading

import numpy as np

from reflexcore import evaluate, pathway
from reflexcore.names import KNEES
from reflexcore.preset import load_preset, objective_for


def test_concurrent_calls_do_not_share_a_simulator():
    walk = load_preset("walk_fwd_mujoco")
    rng = np.random.default_rng(5)
    batches = [pathway.clip_vector(walk.params + rng.normal(0, 0.05, (3, walk.params.size))) for _ in range(4)]
    alone = [evaluate.evaluate_batch(P, walk, duration=0.6, nthread=1, late_from=0.3) for P in batches]
    together: dict[int, evaluate.Evaluation] = {}
    start = threading.Barrier(len(batches))

    def work(i):
        start.wait()
        together[i] = evaluate.evaluate_batch(batches[i], walk, duration=0.6, nthread=1, late_from=0.3)
    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(batches))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i, ev in enumerate(alone):
        assert np.array_equal(together[i].cost, ev.cost) and np.array_equal(together[i].late_distance, ev.late_distance)
    # the batches differ, so equal results are not a coincidence of identical inputs
    assert len({float(ev.cost[0]) for ev in alone}) == len(batches)
    # each simulator is back in the pool, one per call that ran at once
    assert len(evaluate._SIMS[(3, 0.001, walk.physics)]) >= 2


def test_com_track_is_the_recorded_com_and_changes_no_result(speeding_walker):
    """Evaluation.com_track: the whole-body COM x every TRACK_DT s equals a recorded run's at the same
    times (bit for bit), is NaN after a fall, and sampling it leaves cost and fall time as simulate's."""
    from reflexcore.objective import cost_terms
    from reflexcore.simulator import simulate
    w = speeding_walker  # falls at 6.28 s on its physics
    ev = evaluate.evaluate_batch(w.params[None], w, duration=8.0, nthread=1)
    r = simulate(w.params, w.qpos_si(), w.qvel_si(), 8.0, physics=w.physics, record_dt=evaluate.TRACK_DT)
    n = r.com.shape[0]
    assert ev.t_sim[0] == r.t_sim and ev.distance[0] == r.distance
    np.testing.assert_array_equal(ev.com_track[0, :n], r.com[:, 0])
    assert np.all(np.isnan(ev.com_track[0, n:])) and ev.com_track.shape[1] == 17
    assert ev.cost[0] == cost_terms(r.distance, r.t_sim, r.effort, objective_for(w, 8.0))[0]


def test_knee_track_is_the_recorded_peak_knee_per_window(speeding_walker):
    """Evaluation.knee_track: per 0.5 s window, the largest knee angle of either leg among a recorded
    run's 10 ms samples in that window (bit for bit), the start in column 0, NaN after the fall."""
    from reflexcore.simulator import simulate
    w = speeding_walker  # falls at 6.28 s on its physics
    ev = evaluate.evaluate_batch(w.params[None], w, duration=8.0, nthread=1)
    r = simulate(w.params, w.qpos_si(), w.qvel_si(), 8.0, physics=w.physics, record_dt=evaluate.KNEE_DT)
    knee = r.coords[:, list(KNEES)].max(axis=1)
    steps = np.round(r.time / evaluate.KNEE_DT).astype(int)  # samples every 10 ms
    per = int(round(evaluate.TRACK_DT / evaluate.KNEE_DT))
    want = [knee[0]] + [knee[(steps > (j - 1) * per) & (steps <= j * per)].max() for j in range(1, 14)]
    np.testing.assert_array_equal(ev.knee_track[0, :14], want)
    assert np.all(np.isnan(ev.knee_track[0, 14:])) and ev.knee_track.shape == ev.com_track.shape
    assert np.degrees(np.nanmax(ev.knee_track)) > 20  # this walker hyperextends: the track is not all flexion



def test_scuffs_are_the_short_foot_contacts_of_a_1_ms_record():
    """Evaluation.scuffs (counted in the kernel) equals an independent count on a 1 ms record: each
    foot's contact episodes (vertical GRF > 0) that begin at or after SCUFF_FROM and end within
    SCUFF_MAX. walk_fwd_paper brushes the ground mid-swing with each foot in every stride; the run
    does not."""
    from reflexcore.preset import load_preset
    from reflexcore.simulator import SCUFF_FROM, SCUFF_MAX, simulate
    counts = {}
    for name in ("walk_fwd_paper", "run"):
        p = load_preset(name)
        ev = evaluate.evaluate_batch(p.params[None], p, duration=6.0, nthread=1)
        r = simulate(p.params, p.qpos_si(), p.qvel_si(), 6.0, physics=p.physics, record_dt=0.001)
        n = 0
        for leg in (0, 1):
            c = np.concatenate([r.grf[:, leg, 1] > 0, [False]])
            on = np.flatnonzero(c[1:] & ~c[:-1]) + 1
            off = np.flatnonzero(~c[1:] & c[:-1]) + 1
            for a in on:
                b = off[off > a]
                if b.size and b[0] < len(r.time) and r.time[a] >= SCUFF_FROM - 1e-9 and (b[0] - a) * 0.001 < SCUFF_MAX:
                    n += 1
        assert ev.scuffs[0] == n, name
        counts[name] = n
    assert counts["walk_fwd_paper"] >= 8 and counts["run"] == 0
