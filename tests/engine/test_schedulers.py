"""Per-sample work gives the same bytes whichever scheduler runs it."""

import json

import pytest

from tests.engine.conftest import Toy


def _content_hashes(toy: Toy, sets) -> dict[str, str]:
    out = {}
    for st in toy.runner(sets).plan():
        m = json.loads((toy.cache / st.name / st.key[:16] / "manifest.json").read_text())
        out[st.name] = m["content_hash"]
    return out


def _run_with(toy: Toy, monkeypatch, scheduler):
    monkeypatch.setenv("HOI_TEST_COUNTER_DIR", str(toy.counters))
    sets = ["source.n=9"]
    toy.run(scheduler=scheduler, sets=sets)
    assert toy.items("source") == 9
    return _content_hashes(toy, sets)


@pytest.mark.slow  # starts worker processes and a dask cluster
def test_processes_and_tcp_cluster_match_sync(tmp_path, monkeypatch):
    from dask.distributed import LocalCluster

    reference = _run_with(Toy(tmp_path / "sync"), monkeypatch, "sync")
    assert _run_with(Toy(tmp_path / "threads"), monkeypatch, "threads") == reference
    assert _run_with(Toy(tmp_path / "processes"), monkeypatch, "processes") == reference
    remote = Toy(tmp_path / "tcp")
    monkeypatch.setenv("HOI_TEST_COUNTER_DIR", str(remote.counters))  # the cluster's workers inherit it
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert _run_with(remote, monkeypatch, cluster.scheduler_address) == reference


def test_unknown_scheduler_is_a_config_error(toy):
    from hoi_pipeline.engine.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown scheduler 'gpu'"):
        toy.runner(scheduler="gpu")


def _square(x):
    return x * x


def test_a_cluster_holds_a_bounded_window_of_chunks_and_frees_each_result_once_taken():
    from hoi_pipeline.engine.executor import IN_FLIGHT_PER_THREAD, Executor

    executor = Executor("threads", workers=2)
    chunks = [(i, [i, i + 100]) for i in range(40)]
    seen, held = {}, []
    try:
        for index, results in executor.run(_square, chunks):
            seen[index] = results
            held.append(len(executor._client.futures))  # the futures (results) the client still refers to
    finally:
        executor.close()
    assert seen == {i: [i * i, (i + 100) ** 2] for i in range(40)}
    # the window (4 per thread, 2 threads) plus results whose release is still on its way
    # through the client's event loop: bounded, never all 40 chunks as when every future was kept
    assert max(held) <= 2 * IN_FLIGHT_PER_THREAD * 2 < len(chunks)
