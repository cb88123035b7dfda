"""isotruss.studies.workspace: in-process (rayon) against single jobs and a Dask LocalCluster."""

from __future__ import annotations

import numpy as np
import pytest

import isotruss
from isotruss import Truss, studies

SETS = [(), (1,)]
DIRECTIONS = 4


@pytest.fixture(scope="module")
def truss():
    return Truss.preset("testbed-2d")


@pytest.fixture(scope="module")
def in_process(truss):
    return studies.workspace(truss, SETS, DIRECTIONS)


def same(a, b):
    assert a.keys() == b.keys()
    for label in a:
        ra, rb = a[label], b[label]
        assert ra["area_m2"] == rb["area_m2"]
        assert ra["boundary"].tolist() == rb["boundary"].tolist()
        for da, db in zip(ra["directions"], rb["directions"]):
            assert da.keys() == db.keys()
            for k in da:
                va, vb = da[k], db[k]
                if isinstance(va, np.ndarray):
                    assert va.tolist() == vb.tolist(), k
                else:
                    assert va == vb, k


def test_in_process_equals_one_job_at_a_time(truss, in_process):
    assert set(in_process) == {"nominal", "R1"}
    for i, s in enumerate(SETS):
        region = in_process[Truss.failure_set_label(list(s))]
        for k in range(DIRECTIONS):
            one = isotruss._isotruss.sweep_job(truss, list(s), k, directions=DIRECTIONS)
            assert one["end"] == region["directions"][k]["end"]
        assert region["area_m2"] > 0


def test_matches_the_command_line_sweep(truss, in_process, cli):
    report = cli("workspace", "--directions", str(DIRECTIONS), "--method", "sweep", "--failures", "single",
                 "--barrier", "dtcbf", "--quiet")
    assert report["sweep"]["nominal"]["area_m2"] == in_process["nominal"]["area_m2"]
    assert report["sweep"]["nominal"]["boundary"] == in_process["nominal"]["boundary"].tolist()
    r1 = report["sweep"]["single"][0]
    assert r1["label"] == "R1" and r1["area_m2"] == in_process["R1"]["area_m2"]


def test_dask_local_cluster_gives_identical_results(truss, in_process):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed (pip install ./python[dask])")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_cluster = studies.workspace(truss, SETS, DIRECTIONS, client=client)
    same(in_process, on_cluster)


def test_bad_settings(truss):
    with pytest.raises(ValueError, match="sweep settings"):
        studies.workspace(truss, SETS, DIRECTIONS, barier="dtcbf")
    with pytest.raises(isotruss.TrussError):
        studies.workspace(truss, [(9,)], DIRECTIONS)
