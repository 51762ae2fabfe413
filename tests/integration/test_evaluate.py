"""evaluate_batch from several threads at once (two chunks on one Dask worker): each call gets its
own simulators, so results equal those of the calls made one after the other."""
from __future__ import annotations

import threading

import numpy as np

from reflexcore import evaluate, pathway
from reflexcore.preset import load_preset


def test_concurrent_calls_do_not_share_a_simulator():
    walk = load_preset("walk_fwd")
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
