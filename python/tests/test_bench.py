"""The benchmark suite from Python (isotruss.bench): Python solvers are measured and judged
exactly as the Rust backends, on the suite's own problem files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import isotruss
from isotruss import _isotruss, bench


@pytest.fixture(scope="module")
def problem_dir(tmp_path_factory):
    """The hs subset and a small paper subset (testbed, single failures), best known
    objectives included, written by the suite."""
    d = tmp_path_factory.mktemp("suite")
    _isotruss.cli_json(
        "bench",
        isotruss.Truss.preset("testbed-2d"),
        ["--suite", "--subset", "hs,paper", "--suite-trusses", "testbed-2d", "--max-failures", "1",
         "--no-rollouts", "--suite-repeats", "1", "--multistart", "1", "--write-problems", str(d)],
    )
    return d


@pytest.fixture(scope="module")
def hs(problem_dir):
    return bench.load(problem_dir / "hs.json")


@pytest.fixture(scope="module")
def paper(problem_dir):
    return bench.load(problem_dir / "paper.json")


def _violation(p, z):
    """Worst violation of z, computed here from the problem's data and callbacks."""
    d = p.data()
    v = [0.0]
    if d["A_eq"].shape[0]:
        v.append(np.max(np.abs(d["A_eq"] @ z - d["b_eq"])))
    if d["A_in"].shape[0]:
        r = d["A_in"] @ z - d["b_in"]
        v.append(np.max(np.maximum(r[np.isfinite(r)], 0.0), initial=0.0))
    if d["num_ineq"]:
        v.append(np.max(np.maximum(-p.ineq(z)[0], 0.0)))
    if d["num_eq"]:
        v.append(np.max(np.abs(p.eq(z)[0])))
    return float(max(v))


def test_problem_files_load_with_best_known_objectives(hs, paper):
    assert len(hs) == 24
    assert {p.kind for p in hs} == {"hs"} and {p.kind for p in paper} == {"step"}
    # 4 square-path and 4 × 2 radial poses, × (no failure + 6 single failures).
    assert len(paper) == 12 * 7
    assert all(p.best_known is not None for p in hs)


def test_measure_agrees_with_an_independent_evaluation(hs):
    rng = np.random.default_rng(0)
    for p in hs:
        z = p.start + rng.normal(size=p.num_vars)
        f, v = p.measure(z)
        assert math.isclose(v, _violation(p, z), rel_tol=1e-12, abs_tol=1e-12), p.id
        g = p.objective(z)
        assert f == g[0]
        # The gradient against central differences.
        for i in range(p.num_vars):
            e = np.zeros(p.num_vars)
            e[i] = 1e-6
            fd = (p.objective(z + e)[0] - p.objective(z - e)[0]) / 2e-6
            assert abs(fd - g[1][i]) <= 1e-4 * (1 + abs(g[1][i])), (p.id, i)


def test_scipy_slsqp_beside_a_backend(hs):
    pytest.importorskip("scipy")
    out = bench.run(hs, {"scipy-slsqp": bench.scipy_slsqp}, backends=["sqp-clarabel"], repeats=1, time_limit=60.0)
    recs = [r for r in out["records"] if r["solver"] == "scipy-slsqp"]
    assert len(recs) == len(hs)
    by_id = {p.id: p for p in hs}
    for r in recs:
        p = by_id[r["problem"]]
        if r["success"][0]:
            # Judged by the rule, checked here from the data.
            scale = max(abs(p.best_known), 1.0)
            assert r["objective"] <= p.best_known + 1e-3 * scale
    low = {s["solver"]: s["accuracies"][0] for s in out["summary"]}
    # SLSQP solves most of the collection from the standard starts.
    assert low["scipy-slsqp"]["success_rate"] >= 0.8
    assert low["sqp-clarabel"]["success_rate"] >= 0.9
    for s in out["summary"]:
        for a in s["accuracies"]:
            taus = [t for t, _ in a["profile"]]
            rhos = [r for _, r in a["profile"]]
            assert taus == sorted(taus) and rhos == sorted(rhos)
            assert math.isclose(rhos[-1], a["success_rate"], abs_tol=1e-12)


def test_scipy_slsqp_on_step_problems(paper):
    pytest.importorskip("scipy")
    out = bench.run(paper[:14], {"scipy-slsqp": bench.scipy_slsqp}, repeats=1, time_limit=60.0)
    s = out["summary"][0]
    assert s["problems"] >= 10
    assert s["accuracies"][0]["success_rate"] >= 0.9


def test_a_lying_solver_is_refused_and_counted(hs):
    def liar(p):
        d = p.data()
        z = np.asarray(p.start, dtype=float).copy()
        a = d["A_eq"][0]
        return {"z": z + a * ((d["b_eq"][0] - a @ z + 0.01) / (a @ a)), "status": "solved"}

    with_eq = [p for p in hs if p.data()["A_eq"].shape[0] > 0]
    assert len(with_eq) >= 4
    out = bench.run(with_eq, {"liar": liar}, repeats=1)
    for r in out["records"]:
        assert r["status"] == "constraint_violation" and r["max_violation"] >= 0.0099
        assert not any(r["success"]) and all(r["claimed_unverified"])
    acc = out["summary"][0]["accuracies"]
    assert all(a["claimed_unverified"] == len(with_eq) and a["solved"] == 0 for a in acc)


def test_unsupported_and_crashing_solvers(hs):
    def refuses(p):
        raise NotImplementedError("no nonlinear rows")

    def crashes(p):
        raise RuntimeError("boom")

    out = bench.run(hs[:3], {"refuses": refuses, "crashes": crashes}, repeats=1)
    by = {s["solver"]: s for s in out["summary"]}
    assert by["refuses"]["unsupported"] == 3 and by["refuses"]["problems"] == 0
    assert by["crashes"]["errors"] == 3 and by["crashes"]["accuracies"][0]["solved"] == 0


def test_the_shifted_geometric_mean_is_the_suite_formula(hs):
    out = bench.run(hs, {}, backends=["sqp-clarabel"], repeats=1, time_limit=60.0)
    recs = [r for r in out["records"] if r["outcome"] in ("ran", "error")]
    for k, a in enumerate(out["summary"][0]["accuracies"]):
        t = np.array([r["time_us"] if r["success"][k] else 60e6 for r in recs])
        expected = math.exp(np.mean(np.log(t + 10.0))) - 10.0
        assert math.isclose(a["shifted_geomean_us"], expected, rel_tol=1e-9)


@pytest.fixture(scope="module")
def doubles(tmp_path_factory):
    """The testbed's paper problems with every failure set of at most two rollers: some are
    proven infeasible (the certificate is in the file, checked when it is loaded)."""
    d = tmp_path_factory.mktemp("doubles")
    _isotruss.cli_json(
        "bench",
        isotruss.Truss.preset("testbed-2d"),
        ["--suite", "--subset", "paper", "--suite-trusses", "testbed-2d", "--max-failures", "2",
         "--no-rollouts", "--suite-repeats", "1", "--multistart", "1", "--quiet",
         "--write-problems", str(d)],
    )
    return bench.load(d / "paper.json")


def test_a_proven_infeasible_problem_is_solved_by_reporting_it(doubles):
    infeasible = [p for p in doubles if p.infeasible]
    assert infeasible and all(p.best_known is None for p in infeasible)
    # The equalities of each are inconsistent, checked here by ranks.
    for p in infeasible:
        d = p.data()
        a, b = d["A_eq"], d["b_eq"]
        assert np.linalg.matrix_rank(np.column_stack([a, b])) > np.linalg.matrix_rank(a), p.id
    # Only the claim "infeasible" succeeds there, whatever the point.
    p = infeasible[0]
    assert p.success(np.inf, np.inf, "infeasible") == [True] * 3
    assert p.success(0.0, 0.0, "solved") == [False] * 3

    def claims_solved(q):
        return {"z": np.zeros(q.num_vars), "status": "solved"}

    def says_infeasible(q):
        return {"z": np.zeros(q.num_vars), "status": "infeasible"}

    out = bench.run(infeasible, {"claims": claims_solved, "honest": says_infeasible},
                    backends=["sqp-clarabel"], repeats=1, time_limit=60.0)
    by = {s["solver"]: s["accuracies"] for s in out["summary"]}
    n = len(infeasible)
    assert all(a["solved"] == n for a in by["honest"]) and all(a["solved"] == n for a in by["sqp-clarabel"])
    assert all(a["solved"] == 0 and a["claimed_unverified"] == n for a in by["claims"])


casadi = pytest.mark.skipif(not bench.casadi_available(), reason="casadi is not installed")


@casadi
def test_casadi_ipopt_on_the_hs_collection(hs):
    out = bench.run(hs, {"casadi-ipopt": bench.casadi_ipopt}, backends=["sqp-clarabel"], repeats=1,
                    time_limit=60.0)
    assert len([r for r in out["records"] if r["solver"] == "casadi-ipopt"]) == len(hs)
    for p in hs:
        res = bench.casadi_ipopt(p)
        if res["status"] == "solved":
            # IPOPT's point, measured here from the problem's data: within IPOPT's own
            # constraint tolerance (1e-10) up to rounding.
            assert _violation(p, np.asarray(res["z"], dtype=float)) <= 1e-8, p.id
    s = {x["solver"]: x for x in out["summary"]}["casadi-ipopt"]
    # Measured: every problem at every accuracy (without the bound relaxation IPOPT's
    # points sit 1e-8 outside inequality rows, failing the high accuracy on 15 of 24).
    for a in s["accuracies"]:
        assert a["success_rate"] >= 0.9, a


@casadi
def test_casadi_ipopt_on_step_problems_agrees_with_the_backends(paper, doubles):
    sample = paper[:14] + [p for p in doubles if p.infeasible]
    out = bench.run(sample, {"casadi-ipopt": bench.casadi_ipopt}, backends=["sqp-clarabel"],
                    repeats=1, time_limit=60.0)
    recs = {(r["problem"], r["solver"]): r for r in out["records"]}
    for p in paper[:14]:
        c, s = recs[(p.id, "casadi-ipopt")], recs[(p.id, "sqp-clarabel")]
        assert c["success"][1], (p.id, c)
        # Both optimal: the objectives agree to the medium tolerance.
        assert abs(c["objective"] - s["objective"]) <= 1e-6 * max(abs(s["objective"]), 1e-6), p.id
    s = {x["solver"]: x for x in out["summary"]}["casadi-ipopt"]
    assert s["problems"] == len(sample)
    # A claimed solution on an infeasible problem is never a success.
    for p in sample:
        if p.infeasible:
            r = recs[(p.id, "casadi-ipopt")]
            assert r["success"][0] == (r["claimed_status"] == "infeasible"), r
