"""Exact mode's rounds, budgets, labels and workers, and the ball tree of the
segment–mesh distance: each against an independent computation (tests/support/oracle.py,
sampled poses × configurations) or against the serial run."""

from __future__ import annotations

import multiprocessing
import pickle
import subprocess
import sys
import threading

import numpy as np
import pytest
import trimesh
from cablespan.geometry.errors import Cancelled, InputError
from cablespan.geometry.exact.pieces import piece_tree
from cablespan.geometry.exact.pool import ForkPool, open_pool
from cablespan.geometry.exact.runner import PairRunner
from cablespan.geometry.exact.scheduler import DEFAULT_ENGINE, Scheduler, decision_stages
from cablespan.geometry.exact.search import verify_exact
from cablespan.geometry.kernels.distance import segments_tree_nearest
from cablespan.geometry.model.device import make_link
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.search import LinkGeometry, verify_spans
from support.oracle import check_witness, scipy_ends, segment_mesh_distance


def test_tree_nearest_matches_the_oracle_on_every_subtree():
    """The ball tree's culling never skips the nearest triangle: from any node of the
    tree, the distance equals the brute-force minimum over that node's triangles."""
    rng = np.random.default_rng(3)
    meshes = [
        trimesh.creation.capsule(height=0.3, radius=0.03, count=[12, 12]),
        trimesh.creation.annulus(r_min=0.1, r_max=0.2, height=0.05, sections=24),
        trimesh.creation.icosphere(subdivisions=2, radius=0.2),
    ]
    for mesh in meshes:
        link = make_link("m", mesh.vertices, mesh.faces)
        tree = piece_tree(LinkGeometry(link))
        n_nodes = tree.tri_start.shape[0]
        assert n_nodes == 2 * link.triangles.shape[0] - 1
        k = 120
        p0 = rng.uniform(-0.5, 0.5, (k, 3))
        p1 = p0 + rng.normal(size=(k, 3)) * rng.choice([0.0, 0.05, 1.0], (k, 1))
        p1[: k // 5] = -p0[: k // 5]  # through the middle
        roots = rng.integers(0, n_nodes, k)
        roots[: k // 3] = 0
        args = (
            p0,
            p1,
            link.vertices,
            *tree.tree_arrays(),
            roots,
        )
        none = np.full(k, -1, dtype=np.int64)
        d, s_pt, m_pt, tri = segments_tree_nearest(*args, none)
        for j in range(k):
            tris = tree.triangles[tree.tri_start[roots[j]] : tree.tri_stop[roots[j]]]
            ref = segment_mesh_distance(p0[j], p1[j], link.vertices, tris)
            assert d[j] == pytest.approx(ref, abs=1e-12)
            assert np.linalg.norm(s_pt[j] - m_pt[j]) == pytest.approx(d[j], abs=1e-12)
            assert tree.tri_start[roots[j]] <= tri[j] < tree.tri_stop[roots[j]]
            one = segment_mesh_distance(p0[j], p1[j], link.vertices, tree.triangles[tri[j]][None])
            assert one == pytest.approx(d[j], abs=1e-12)  # the nearest triangle it names
        # a hint (any triangle, inside the node or not) seeds the search only: the
        # same exact minimum
        hints = rng.integers(-1, tree.triangles.shape[0], k)
        d2, _, _, _ = segments_tree_nearest(*args, hints)
        assert np.allclose(d2, d, rtol=0.0, atol=1e-15)
        d3, _, _, _ = segments_tree_nearest(*args, tri)  # the nearest itself as the hint
        assert np.allclose(d3, d, rtol=0.0, atol=1e-15)
        # the tree's balls hold their triangles
        for node in rng.integers(0, n_nodes, 50):
            pts = link.vertices[tree.triangles[tree.tri_start[node] : tree.tri_stop[node]]]
            gap = np.linalg.norm(pts.reshape(-1, 3) - tree.node_centre[node], axis=1)
            assert gap.max() <= tree.node_radius[node]


def same_result(a, b) -> None:
    """Two runs of a pair agree bit for bit: verdict, bounds, nodes, labels, witness."""
    assert (a.cable, a.link, a.verdict) == (b.cable, b.link, b.verdict)
    assert a.lower_m == b.lower_m and a.upper_m == b.upper_m and a.nodes == b.nodes
    assert (a.closed, a.stop_reason, a.witness_kind) == (b.closed, b.stop_reason, b.witness_kind)
    for name in ("position_m", "angles_rad", "config", "cable_platform", "link_platform"):
        assert np.array_equal(getattr(a.witness, name), getattr(b.witness, name)), name


def sampled_soundness(robot, ws, sweep, pairs, m: int, seed: int) -> None:
    """No sampled pose × configuration comes closer than a reported lower bound."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(ws.position_min, ws.position_max, (m, 3))
    ang = rng.uniform(ws.angle_min, ws.angle_max, (m, 3))
    q = rng.uniform(sweep.lower, sweep.upper, (m, len(sweep.names)))
    tfs = sweep.link_transforms(q)
    names = [lk.name for lk in sweep.device.links]
    for pair in pairs:
        i, ell = robot.names.index(pair.cable), names.index(pair.link)
        ends = scipy_ends("XYZ", robot.base_anchors[i], pos, ang)
        link = sweep.device.links[ell]
        for j in range(m):
            verts = link.vertices @ tfs[j, ell, :3, :3].T + tfs[j, ell, :3, 3]
            d = segment_mesh_distance(robot.platform_anchors[i], ends[j], verts, link.triangles)
            assert d >= pair.lower_m


@pytest.mark.service
@pytest.mark.parametrize("clearance", [True, False])
def test_two_workers_give_the_serial_verdicts_and_bounds(stabilizer, clearance):
    """Clearance (decide, then refine) and plain decisions (span-clear pairs keep span
    mode's verdict): the same per-pair results, witnesses and labels in one process
    and in two workers; two workers report every pair's progress."""
    robot, ws, spans, sweep = stabilizer
    opts = dict(clearance=clearance, tolerance_m=5e-3, max_nodes=1000, time_limit_s=600.0)
    serial = verify_exact(spans, sweep, ExactOptions(**opts))
    seen = []
    both = verify_exact(spans, sweep, ExactOptions(workers=2, **opts), progress=seen.append)
    for a, b in zip(serial.pairs, both.pairs, strict=True):
        same_result(a, b)
        check_witness(robot, sweep, b)
    assert both.nodes == serial.nodes
    last = {}
    for report in seen:
        assert report.pairs == len(both.pairs) and report.lower_m <= report.upper_m
        last[report.pair] = report
    assert sorted(last) == list(range(len(both.pairs)))
    for k, pair in enumerate(both.pairs):
        assert (last[k].nodes, last[k].upper_m) == (pair.nodes, pair.upper_m)
    if clearance:
        sampled_soundness(robot, ws, sweep, both.pairs[::3], 100, 12)


@pytest.mark.service
def test_a_search_resumes_in_either_worker_as_if_never_stopped(stabilizer):
    """The workers keep each pair's search; a pair resumed in its own worker (no open
    nodes sent) or in the other one (its open nodes travel; the search it left
    there is stale), after a decision or after the time cap cut it (0 s: before
    its first node; 5 ms: somewhere in its 400 nodes), ends exactly as the
    uninterrupted search in one process."""
    _, _, spans, sweep = stabilizer
    opts = ExactOptions(clearance=True, tolerance_m=5e-3, max_nodes=400, workers=2)
    span = verify_spans(spans, sweep, opts.span_options())
    serial_runner = PairRunner(spans, sweep, opts, span)
    keys = [9, 20, 14, 5]  # pairs with 1,300–2,600 nodes to 0.1 mm

    def quiet(*_):
        return None

    serial = {}
    for k in keys:
        decided = serial_runner.run(k, "decide", None, 400, 600.0, quiet, None)
        serial[k] = serial_runner.run(k, "refine", decided, 400, 600.0, quiet, None)
    pool = ForkPool(PairRunner(spans, sweep, opts, span), 2, None)
    try:
        for j, k in enumerate(keys):
            pool.submit(0, k, "decide", None, (400, 600.0))
            ((_, out),) = pool.collect()
            assert out["more"] and out["heap_state"] is not None and pool.owner[k] == 0
            if j >= 2:  # the time cap cuts it: it stops with its open nodes
                pool.submit(j % 2, k, "refine", out, (400, 0.0 if j == 2 else 0.005))
                ((_, out),) = pool.collect()
                assert out["reason"] == "time" and out["heap_state"] is not None
            w = 1 - j % 2 if j >= 2 else j % 2  # pairs 0, 2 stay, 1, 3 move
            pool.submit(w, k, "refine", out, (400, 600.0))
            ((_, out),) = pool.collect()
            assert pool.owner[k] == w and out["heap_state"] is None  # it will not resume
            ref = serial[k]
            assert (out["lower"], out["nodes"], out["reason"]) == (
                ref["lower"],
                ref["nodes"],
                ref["reason"],
            )
            assert out["best"].distance_m == ref["best"].distance_m
            assert np.array_equal(out["best"].config, ref["best"].config)
            assert np.array_equal(out["best"].position_m, ref["best"].position_m)
    finally:
        pool.close()


@pytest.mark.service
def test_workers_take_the_pairs_longest_last_time_first(stabilizer):
    """Each call remembers, in the scheduler its caller owns, the nodes of every pair's
    rounds; the workers of the next call with that scheduler take the rounds in that
    order, most nodes first (pairs not seen before first), and the results stay those
    of one process."""
    _, _, spans, sweep = stabilizer
    opts = dict(clearance=True, tolerance_m=5e-3, max_nodes=300, time_limit_s=600.0)
    submitted: list[tuple[int, str]] = []

    def recording(runner, workers, report, cancel):
        pool = open_pool(runner, workers, report, cancel)
        submit = pool.submit

        def record(w, k, phase, prev, budget):
            submitted.append((k, phase))
            submit(w, k, phase, prev, budget)

        pool.submit = record
        return pool

    scheduler = Scheduler(pools=recording)
    serial = verify_exact(spans, sweep, ExactOptions(**opts), engine=scheduler)
    keys = [(p.cable, p.link, True) for p in serial.pairs]
    assert [k for k, phase in submitted if phase == "decide"] == list(range(len(keys)))
    for key, pair in zip(keys, serial.pairs, strict=True):
        last = scheduler.last_nodes(key)
        assert last["decide"] >= 0 and last["decide"] + last["refine"] == pair.nodes
    assert Scheduler().last_nodes(keys[0]) is None  # nothing shared between schedulers
    order = sorted(range(len(keys)), key=lambda k: scheduler.rank(keys[k], "refine", None))
    refine = [scheduler.last_nodes(keys[k])["refine"] for k in order]
    assert refine == sorted(refine, reverse=True) and refine[0] > refine[-1]
    unseen = ("no such cable", "arm_x", True)
    assert scheduler.rank(unseen, "refine", None) < scheduler.rank(keys[order[0]], "refine", None)
    decide_order = sorted(range(len(keys)), key=lambda k: scheduler.rank(keys[k], "decide", None))
    decide = [scheduler.last_nodes(keys[k])["decide"] for k in decide_order]
    assert decide == sorted(decide, reverse=True)
    submitted.clear()
    both = verify_exact(spans, sweep, ExactOptions(workers=2, **opts), engine=scheduler)
    # the two workers take the decisions by the first call's nodes, most first
    assert [k for k, phase in submitted if phase == "decide"] == decide_order
    for a, b in zip(serial.pairs, both.pairs, strict=True):
        same_result(a, b)


class StatelessPool:
    """A `PairPool` whose workers keep nothing, as a remote engine's might: every round
    runs in a new `PairRunner` from the pickled outcome of the pair's last round."""

    size = 2

    def __init__(self, runner, workers, report, cancel) -> None:
        self.args = (runner.spans, runner.sweep, runner.options, runner.span)
        self.done: list = []
        self.resumed = 0

    def idle(self) -> list[int]:
        return [] if self.done else [0, 1]

    def pick(self, queue, w, cost):
        return queue.pop(0)

    def submit(self, w, k, phase, prev, budget) -> None:
        state = None
        if prev is not None:
            keep = {"heap_state": prev["heap_state"], "best": prev["best"], "elapsed": 0.0}
            state = pickle.loads(pickle.dumps(keep))
            self.resumed += 1
        out = PairRunner(*self.args).run(k, phase, state, *budget, lambda *a: None, None)
        self.done.append((k, out))

    def collect(self) -> list:
        done, self.done = self.done, []
        return done

    def close(self, stop: bool = False) -> None:
        pass


@pytest.mark.slow
def test_an_engine_whose_workers_keep_nothing_gives_the_serial_results(stabilizer):
    """The pool interface's one rule (docs/exact.md §6.1): a round that runs where the
    pair's search is not held resumes from the open nodes of its last outcome, and the
    results are those of one process, bit for bit."""
    _, _, spans, sweep = stabilizer
    opts = dict(clearance=True, tolerance_m=5e-3, max_nodes=300, time_limit_s=600.0)
    serial = verify_exact(spans, sweep, ExactOptions(**opts), engine=Scheduler())
    pools: list[StatelessPool] = []

    def stateless(*args):
        pools.append(StatelessPool(*args))
        return pools[-1]

    remote = verify_exact(spans, sweep, ExactOptions(**opts), engine=Scheduler(pools=stateless))
    assert len(pools) == 1 and pools[0].resumed == len(serial.pairs)  # every refine resumed
    for a, b in zip(serial.pairs, remote.pairs, strict=True):
        same_result(a, b)


def test_calls_without_an_engine_share_the_default_one(stabilizer):
    """A call that passes no engine runs on `DEFAULT_ENGINE`, which remembers each pair's
    nodes for the next such call, as a caller's own scheduler does."""
    _, _, spans, sweep = stabilizer
    opts = ExactOptions(clearance=True, tolerance_m=1e-2, max_nodes=100, time_limit_s=600.0)
    shared = verify_exact(spans, sweep, opts)
    own = Scheduler()
    mine = verify_exact(spans, sweep, opts, engine=own)
    for a, b in zip(shared.pairs, mine.pairs, strict=True):
        same_result(a, b)
        key = (a.cable, a.link, True)
        last = DEFAULT_ENGINE.last_nodes(key)
        assert last == own.last_nodes(key) and last["decide"] + last["refine"] == a.nodes


@pytest.mark.service
def test_two_workers_share_a_short_time_limit_soundly(stabilizer):
    """A time limit far too short to close the intervals to 1 µm: every pair's share
    is cut by the time cap (stop_reason "time"); whatever the cut,
    every bound stays valid and the collision is never reported clear."""
    robot, ws, spans, sweep = stabilizer
    opts = ExactOptions(
        clearance=True, tolerance_m=1e-6, max_nodes=10**6, time_limit_s=1.5, workers=2
    )
    res = verify_exact(spans, sweep, opts)
    assert any(p.stop_reason == "time" for p in res.pairs)
    for p in res.pairs:
        assert p.lower_m <= p.upper_m
        assert p.closed == (p.upper_m - p.lower_m <= 1e-6)
        if p.verdict == "clear":
            assert p.lower_m > p.margin_m
    assert next(p for p in res.pairs if (p.cable, p.link) == ("8", "arm_z")).verdict != "clear"
    sampled_soundness(robot, ws, sweep, res.pairs[1::4], 40, 13)


@pytest.mark.service
def test_two_threads_running_workers_each_get_their_own_results(stabilizer):
    """Each call forks its workers from its own runner: two threads, each running a
    different exact verification on two workers at once, get the serial results."""
    _, _, spans, sweep = stabilizer
    runs = [
        dict(clearance=True, tolerance_m=5e-3, max_nodes=200, time_limit_s=600.0),
        dict(clearance=False, time_limit_s=600.0),
    ]
    serial = [verify_exact(spans, sweep, ExactOptions(**opts)) for opts in runs]
    got: dict[int, list] = {0: [], 1: []}

    def work(j: int) -> None:
        for _ in range(2):
            got[j].append(verify_exact(spans, sweep, ExactOptions(workers=2, **runs[j])))

    threads = [threading.Thread(target=work, args=(j,)) for j in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for j in range(2):
        assert len(got[j]) == 2  # no thread failed
        for res in got[j]:
            for a, b in zip(serial[j].pairs, res.pairs, strict=True):
                same_result(a, b)


@pytest.mark.service
def test_cancel_stops_the_workers(stabilizer):
    """Cancelling a run on two workers raises `Cancelled` and leaves no worker behind."""
    _, _, spans, sweep = stabilizer
    before = set(multiprocessing.active_children())
    calls = []

    def after_some():
        calls.append(1)
        return len(calls) > 5

    long_run = ExactOptions(clearance=True, tolerance_m=1e-9, max_nodes=10**6, workers=2)
    with pytest.raises(Cancelled):
        verify_exact(spans, sweep, long_run, cancel=after_some)
    assert len(calls) == 6
    assert set(multiprocessing.active_children()) <= before
    flag = threading.Event()
    flag.set()
    with pytest.raises(Cancelled):
        verify_exact(spans, sweep, long_run, cancel=flag)
    assert set(multiprocessing.active_children()) <= before


def test_clearance_decides_every_pair_first_and_labels_open_intervals(stabilizer):
    """A total budget far too small to close the intervals: the collision (cable 8 ×
    arm_z) that the plain decision finds is kept, every pair is decided, and the
    pairs whose interval did not close say so."""
    robot, _, spans, sweep = stabilizer
    plain = verify_exact(spans, sweep, ExactOptions())
    tight = verify_exact(
        spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-5, max_total_nodes=240)
    )
    assert tight.counts() == plain.counts() == {"collision": 1, "clear": 23, "undecided": 0}
    assert sum(p.nodes for p in tight.pairs) <= 240 + 24 * 32
    opened = [p for p in tight.pairs if not p.closed]
    assert opened, "a 240-node budget cannot close 24 intervals to 10 µm"
    for p in tight.pairs:
        assert p.closed == (p.upper_m - p.lower_m <= 1e-5)
        assert p.interval_status == ("closed" if p.closed else "open")
        if not p.closed:
            assert p.stop_reason == "nodes"
        # no pair starves: each got a share of the budget
        assert p.nodes >= 1
        check_witness(robot, sweep, p)
        kind = "collision" if p.verdict == "collision" else "closest_found"
        assert p.witness_kind == kind
    for p in plain.pairs:
        assert p.stop_reason == ("span" if p.span_verdict == "clear" else "decided")


def test_per_pair_time_and_bad_options():
    with pytest.raises(InputError, match="workers"):
        ExactOptions(workers=0)
    with pytest.raises(InputError, match="pair_time_limit_s"):
        ExactOptions(pair_time_limit_s=-1.0)
    with pytest.raises(InputError, match="max_total_nodes"):
        ExactOptions(max_total_nodes=0)


def test_decision_stages_grow_to_the_pair_budget():
    """The decisions' node caps: 512, ×4 each, below the pair's budget, then it."""
    assert decision_stages(50_000) == [512, 2048, 8192, 32768, 50_000]
    assert decision_stages(512) == [512]
    assert decision_stages(100) == [100]


def test_a_decision_in_stages_splits_the_nodes_of_one_round():
    """A decision stopped at a stage's cap (512 nodes) and resumed to the pair's budget
    ends bit for bit where one round over the whole budget does (the batches near a
    stage's end are sized by the budget, so the same nodes are split): the UR5 at ±30°,
    cable 7 × wrist_3_link, undecided after 1,200 nodes either way; and a pair that
    decides within the stage stops there."""
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    robot, ws, sweep = arm_scene("ur5", "home30")
    spans = compute_spans(robot, ws)
    opts = ExactOptions(max_nodes=1200)
    span = verify_spans(spans, sweep, opts.span_options())
    k = [(p.cable, p.link) for p in span.pairs].index(("7", "wrist_3_link"))

    def quiet(*_):
        return None

    whole = PairRunner(spans, sweep, opts, span).run(k, "decide", None, 1200, 600.0, quiet, None)
    staged_runner = PairRunner(spans, sweep, opts, span)
    first = staged_runner.run(k, "decide", None, 512, 600.0, quiet, None)
    assert first["reason"] == "nodes" and 512 <= first["nodes"] < 520 and first["more"]
    sent = pickle.dumps(first)  # its open nodes as another worker receives them
    # resumed in the process that holds the search, or elsewhere from its open nodes
    for runner, state in ((staged_runner, first), (PairRunner(spans, sweep, opts, span), None)):
        state = pickle.loads(sent) if state is None else state
        out = runner.run(k, "decide", state, 1200, 600.0, quiet, None)
        assert (out["lower"], out["nodes"], out["reason"]) == (
            whole["lower"],
            whole["nodes"],
            whole["reason"],
        )
        assert out["best"].distance_m == whole["best"].distance_m
        assert np.array_equal(out["best"].config, whole["best"].config)
        assert np.array_equal(out["best"].position_m, whole["best"].position_m)
    assert whole["reason"] == "nodes" and whole["nodes"] >= 1200


def test_a_search_stopped_before_its_scatter_resumes_as_if_never_stopped():
    """The scatter of a chain's pair runs once its search has split
    `SCATTER_AFTER_NODES` nodes undecided (docs/exact.md §8.10), whatever the rounds:
    the UR5 at ±30°, cable 7 × wrist_3_link, stopped at 40 nodes (not scattered yet)
    and resumed elsewhere from its pickled state to 200 nodes, ends bit for bit where
    one round of 200 nodes does, and both have scattered."""
    from cablespan.geometry.exact.upper import SCATTER_AFTER_NODES
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    robot, ws, sweep = arm_scene("ur5", "home30")
    spans = compute_spans(robot, ws)
    opts = ExactOptions(max_nodes=200)
    span = verify_spans(spans, sweep, opts.span_options())
    k = [(p.cable, p.link) for p in span.pairs].index(("7", "wrist_3_link"))

    def quiet(*_):
        return None

    whole = PairRunner(spans, sweep, opts, span).run(k, "decide", None, 200, 600.0, quiet, None)
    first = PairRunner(spans, sweep, opts, span).run(k, "decide", None, 40, 600.0, quiet, None)
    assert first["nodes"] < SCATTER_AFTER_NODES < whole["nodes"]
    assert not first["heap_state"]["scattered"] and whole["heap_state"]["scattered"]
    state = pickle.loads(pickle.dumps(first))
    out = PairRunner(spans, sweep, opts, span).run(k, "decide", state, 200, 600.0, quiet, None)
    assert out["heap_state"]["scattered"]
    assert (out["lower"], out["nodes"], out["reason"]) == (
        whole["lower"],
        whole["nodes"],
        whole["reason"],
    )
    assert out["best"].distance_m == whole["best"].distance_m
    assert np.array_equal(out["best"].config, whole["best"].config)
    # the scatter found a nearer witness than the centres of the first 40 nodes
    assert whole["best"].distance_m < first["best"].distance_m


@pytest.mark.service
def test_an_arm_gives_the_same_results_on_one_and_two_workers():
    """The UR5 at ±30° about home, 600 nodes per pair (its decisions in two stages,
    512 then 600): every pair's verdict, bounds, nodes and witness the same in one
    process and in two workers, and every witness re-checks by the hand-written
    distance."""
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    robot, ws, sweep = arm_scene("ur5", "home30")
    spans = compute_spans(robot, ws)
    opts = dict(max_nodes=600, time_limit_s=600.0)
    serial = verify_exact(spans, sweep, ExactOptions(**opts))
    both = verify_exact(spans, sweep, ExactOptions(workers=2, **opts))
    assert serial.nodes == both.nodes and not both.time_limited
    staged = [p for p in serial.pairs if p.nodes > 512]
    assert staged  # some pairs went on past the first stage
    for a, b in zip(serial.pairs, both.pairs, strict=True):
        same_result(a, b)
    for pair in staged:
        check_witness(robot, sweep, pair)


def test_a_runner_scatters_exactly_when_one_of_its_searches_does(stabilizer):
    """`PairRunner.scatters` (whether the searches scatter Sobol starts, and a first
    call guesses its longest pairs) against each pair's own rule (its search scatters
    on two moving coordinates or more): the stabilizer's arms turn on one joint each,
    the UR5's links on a chain."""
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    _robot, _ws, spans, sweep = stabilizer
    robot, ws, arm = arm_scene("ur5", "home30")
    for spans_k, sweep_k, expected in ((spans, sweep, False), (None, arm, True)):
        spans_k = spans_k if spans_k is not None else compute_spans(robot, ws)
        opts = ExactOptions(max_nodes=50)
        span = verify_spans(spans_k, sweep_k, opts.span_options())
        runner = PairRunner(spans_k, sweep_k, opts, span)
        own = [runner.search(k).upper.geometry.dims.shape[0] >= 2 for k in range(len(span.pairs))]
        assert runner.scatters is any(own) is expected


@pytest.mark.service
def test_the_fork_pool_imports_the_sobol_points_once_before_it_forks():
    """A chain's exact search in two workers reads its Sobol points from the shipped
    table and never loads scipy.stats; with a table too small for its box (cut here to
    3 dimensions) scipy.stats is loaded in the parent (each forked worker inherits it)
    though the parent runs no search; a device on single joints leaves it out (warm-up's
    chain and box devices, in a fresh process)."""
    code = (
        "import sys\n"
        "from cablespan.geometry import sobol, warmup\n"
        "from cablespan.geometry.exact.search import verify_exact\n"
        "from cablespan.geometry.io.device_document import device_from_dict\n"
        "from cablespan.geometry.model.robot import robot_from_dict\n"
        "from cablespan.geometry.model.sweep import sweep_from_dict\n"
        "from cablespan.geometry.model.workspace import workspace_from_dict\n"
        "from cablespan.geometry.options import ExactOptions\n"
        "from cablespan.geometry.spans.span_set import compute_spans\n"
        "sobol.TABLE_DIMS = int(sys.argv[2])\n"
        "spans = compute_spans(robot_from_dict(warmup._ROBOT),\n"
        "                      workspace_from_dict(warmup._WORKSPACE))\n"
        "data = {d['name']: d for d in warmup._devices()}[sys.argv[1]]\n"
        "sweep = sweep_from_dict(device_from_dict(data), data.get('sweep'))\n"
        "opts = ExactOptions(workers=2, max_nodes=100, clearance=True, tolerance_m=1e-2)\n"
        "verify_exact(spans, sweep, opts)\n"
        "print('scipy.stats' in sys.modules)\n"
    )
    cases = (("chain", "32", "False"), ("chain", "3", "True"), ("arm", "3", "False"))
    for device, dims, loaded in cases:
        done = subprocess.run(
            [sys.executable, "-c", code, device, dims], capture_output=True, text=True, check=True
        )
        assert done.stdout.strip() == loaded, (device, dims, done.stderr)
