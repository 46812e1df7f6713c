"""abts-eval's worker: the drivability search stops early and replays the rules it played, yet answers as before."""

from __future__ import annotations

import pytest
from conftest import net_path

from abts.envs.cases import sample_cases
from abts.evaluate import runner
from abts.evaluate.metrics import episode_metrics
from tools import bench_eval


def exhaustive(worker: runner.Worker, case) -> tuple[bool, bool]:
    """(avoidable, drivable) the way abts-eval found them before (the bench's reference search), on ``worker``'s
    simulation: every escape, then every plan until a safe one."""
    return bench_eval.exhaustive_worker().classify(worker, case)


@pytest.fixture(scope="module", params=["intersection", "pedestrian"])
def worker(request):
    spec = runner.EvalSpec(net=str(net_path(request.param)), scenario=None, policies=(("idm", "idm"), ("ttc-aeb", "ttc-aeb")))
    worker = runner.Worker(spec)
    yield worker
    worker.close()


def test_the_search_classifies_every_case_as_the_exhaustive_one(worker):
    cases = sample_cases(worker.scenario, 60, seed=3)
    classes = [worker.classify(case) for case in cases]
    worker._replays.clear()
    assert classes == [exhaustive(worker, case) for case in cases]
    assert {drivable for _, drivable in classes} == {True, False} or worker.scenario.kind == "pedestrian"


def test_a_rule_the_search_played_is_replayed_exactly(worker):
    cases = sample_cases(worker.scenario, 60, seed=5)
    replayed = 0
    for case in cases:
        worker.classify(case)
        replayed += (case.case, "idm") in worker._replays
        metrics, _ = worker.play_policies(case)
        assert not worker._replays
        for label in ("idm", "ttc-aeb"):
            outcome, trace = runner.play(worker.env, case, worker.policies[label])
            assert metrics[label] == episode_metrics(worker.scenario, trace, outcome) | {"shield_rate": None}
    assert replayed > 0 or worker.scenario.kind == "pedestrian"


def test_the_requested_rules_are_the_search_plans_and_no_others():
    spec = runner.EvalSpec(
        net=str(net_path("intersection")), scenario=None, policies=(("idm", "idm"), ("idm+shield", "idm+shield"))
    )
    worker = runner.Worker(spec)
    try:
        labels = [label for label, _ in worker.plans]
        assert labels[0] == "idm" and set(labels[1:]) == {None}  # the requested rule first, idm+shield is no plan
        assert worker.plans[0][1] is worker.policies["idm"]
    finally:
        worker.close()
