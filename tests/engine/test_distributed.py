"""Data-parallel training (hoi_pipeline/engine/distributed.py, `hoi run --nproc N`): the launch and
its collectives in real processes (gloo), the runner's refusals, and the tiny profile's
train_pvqvae and train_decoder trained by 2 processes against 1 process at the same global batch."""

import shutil
import sys

import numpy as np
import pytest

from hoi_pipeline.engine import distributed as D
from hoi_pipeline.engine.config import load_pipeline, resolve_params
from hoi_pipeline.engine.distributed import Launch
from hoi_pipeline.engine.errors import ConfigError
from hoi_pipeline.engine.runner import Runner
from tests.conftest import REPO

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="gloo process groups on Linux")


# ------------------------------------------------------------------------------ the library


def _collectives(rows_of, device, log):
    """Run in each process of a launch: what the collectives give there."""
    import torch

    r, w = D.rank(), D.world_size()
    log(f"rank {r} of {w}")
    shard = D.shard(rows_of)
    full = torch.arange(rows_of, dtype=torch.float32)
    gathered = D.gather_rows(full[shard] * 10)
    lin = torch.nn.Linear(2, 1, bias=False)
    lin.weight.data.fill_(float(r))  # rank 0's weights must reach every process
    D.broadcast_module(lin)
    unused = torch.nn.Parameter(torch.ones(1))  # no gradient anywhere: must stay None
    half = torch.nn.Parameter(torch.ones(1))  # a gradient on rank 0 only: the others count zeros
    x = torch.tensor([[1.0, 2.0]]) * (r + 1)
    loss = lin(x).sum() + (half.sum() * 4 if r == 0 else 0)
    loss.backward()
    D.average_gradients([*lin.parameters(), unused, half])
    counts = D.total(torch.tensor([1.0, float(r)]))
    return {"rank": r, "world": w, "device": device, "shard": (shard.start, shard.stop), "gathered": gathered.tolist(),
            "weight": lin.weight.data.tolist(), "grad": lin.weight.grad.tolist(), "unused": unused.grad,
            "half": half.grad.tolist(), "mean": D.mean(r + 1.0), "counts": counts.tolist(),
            "object": D.broadcast_object({"from": r})}


def _fails_on_rank_1(device, log):
    if D.rank() == 1:
        raise ValueError("a deliberate failure on rank 1")
    D.mean(1.0)  # rank 0 waits in a collective: the launcher must stop it
    return "rank 0"


def test_one_process_is_the_identity():
    import torch

    lines = []
    out = D.launch(Launch(), _collectives, (6,), device="cpu", log=lines.append)
    assert out["shard"] == (0, 6) and out["world"] == 1 and out["mean"] == 1.0
    assert out["gathered"] == [0.0, 10.0, 20.0, 30.0, 40.0, 50.0]
    assert out["grad"] == [[1.0, 2.0]] and out["half"] == [4.0] and out["unused"] is None
    assert lines == ["rank 0 of 1"]
    assert D.shard(5) == slice(0, 5)
    t = torch.ones(2)
    assert D.total(t) is t and D.broadcast_object("x") == "x"


def test_two_processes_share_a_batch_and_average_gradients():
    lines = []
    out = D.launch(Launch(nproc=2), _collectives, (6,), device="cpu", log=lines.append)
    assert out["rank"] == 0 and out["world"] == 2 and out["device"] == "cpu"
    assert out["shard"] == (0, 3)
    assert out["gathered"] == [0.0, 10.0, 20.0, 30.0, 40.0, 50.0]  # both shards, in rank order
    assert out["weight"] == [[0.0, 0.0]]  # rank 0's, broadcast
    assert out["grad"] == [[1.5, 3.0]]  # the mean of x over the ranks: (1, 2) and (2, 4)
    assert out["half"] == [2.0] and out["unused"] is None
    assert out["mean"] == 1.5 and out["counts"] == [2.0, 1.0] and out["object"] == {"from": 0}
    assert lines == ["rank 0 of 2"]  # rank 0's log only, in this process


def test_a_failing_process_fails_the_launch_with_its_message():
    with pytest.raises(RuntimeError, match="rank 1 .*ValueError: a deliberate failure on rank 1"):
        D.launch(Launch(nproc=2), _fails_on_rank_1, device="cpu")


def test_launch_options_and_shards_are_checked():
    with pytest.raises(ValueError, match="--node-rank 2"):
        Launch(nproc=1, nnodes=2, node_rank=2, rdzv_endpoint="h:1").check()
    with pytest.raises(ValueError, match="--rdzv-endpoint"):
        Launch(nproc=1, nnodes=2).check()
    with pytest.raises(ValueError, match="at least 1"):
        Launch(nproc=0).check()
    assert Launch(nproc=4, nnodes=2, node_rank=1, rdzv_endpoint="node0:29500").check().world_size == 8


# ------------------------------------------------------------------------------ the runner


def _runner(cache, sets=(), parallel=Launch(), logs=None):
    pipe = load_pipeline(REPO / "pipeline.yaml", cache_root=cache)
    params = resolve_params(pipe, profile="tiny", sets=list(sets))
    return Runner(pipe, params, log=(logs if logs is not None else []).append, parallel=parallel)


@pytest.mark.parametrize("stages, sets, parallel, message", [
    (["train_detector"], (), Launch(nproc=2), "train_detector does not train data-parallel"),
    (["train_pvqvae"], ("train_pvqvae.batch_size=6",), Launch(nproc=4),
     "train_pvqvae.batch_size 6 does not split into 4 equal shards"),
    (["train_decoder"], (), Launch(nproc=1, nnodes=2, node_rank=1, rdzv_endpoint="node0:29500"),
     "trains one data-parallel stage whose inputs are fresh; this one would run dataset, sdf"),
    (["train_pvqvae"], (), Launch(nproc=2, nnodes=2, node_rank=3, rdzv_endpoint="node0:29500"), "--node-rank 3"),
])
def test_the_runner_refuses_what_cannot_train_in_parallel_before_anything_runs(tmp_path, stages, sets, parallel,
                                                                              message):
    runner = _runner(tmp_path / "cache", sets, parallel)
    with pytest.raises(ConfigError, match=message):
        runner.run(stages)
    assert not (tmp_path / "cache" / "dataset").exists()  # refused before the first stage ran


# ------------------------------------------------------------------------------ the tiny profile


@pytest.fixture(scope="module")
def upstream(tiny):
    """The tiny profile's dataset, sdf, train_pvqvae and encode artifacts (one process)."""
    tiny.run("encode")
    return tiny


def _cache_with(tiny, cache, stages):
    for stage in stages:
        shutil.copytree(tiny.cache / stage, cache / stage, symlinks=True)
    return cache


def _train(tiny, cache, stage, upstream_stages, sets, nproc):
    logs = []
    runner = _runner(_cache_with(tiny, cache, upstream_stages), sets, Launch(nproc=nproc), logs)
    runner.run([stage])
    state, folder = runner.artifact(stage)
    assert folder is not None, logs
    return runner.store.manifest(stage, state.key), folder, logs


def _state(folder, name):
    from hoi_pipeline import checkpoints

    return checkpoints.load_checkpoint(folder / name, None)


def _same_training(one, two, curves, checkpoint, rtol, counts=()):
    (m1, f1, _), (m2, f2, logs2) = one, two
    assert m1["key"] == m2["key"]  # the world size is not in the key
    assert m1["summary"]["world_size"] == 1 and m2["summary"]["world_size"] == 2
    assert m2["distributed"] == {"world_size": 2, "nproc_per_node": 2, "nnodes": 1}
    c1, c2 = _state(f1, checkpoint), _state(f2, checkpoint)
    h1, h2 = c1["history"], c2["history"]
    for name in curves:
        assert len(h1[name]) == len(h2[name]) > 1, name
        np.testing.assert_allclose(h2[name], h1[name], rtol=rtol, atol=1e-6, err_msg=name)
    for name in counts:  # a nearest code may flip at a near tie under other float rounding
        np.testing.assert_allclose(h2[name], h1[name], atol=1, err_msg=name)
    assert c1["data"]["best_step"] == c2["data"]["best_step"]
    for k, v in c1["state"].items():
        if k == "quantizer.usage":  # the restarts' count of the codes since the last one: rank 0's rows
            continue
        np.testing.assert_allclose(c2["state"][k].float().numpy(), v.float().numpy(), rtol=1e-3, atol=1e-4,
                                   err_msg=k)
    assert any("step 0: loss" in line for line in logs2)  # rank 0's progress reached the run's log


def test_train_pvqvae_in_two_processes_follows_one_process(upstream, tmp_path):
    sets = ("train_pvqvae.log_every=4",)  # the loss every 4 of the 40 steps; restarts every 10
    one = _train(upstream, tmp_path / "one", "train_pvqvae", ("dataset", "sdf"), sets, 1)
    two = _train(upstream, tmp_path / "two", "train_pvqvae", ("dataset", "sdf"), sets, 2)
    _same_training(one, two, ("loss", "recon", "vq", "val_iou", "val_l1"), "pvqvae.pt", rtol=1e-4,
                   counts=("batch_used", "restarted"))


def test_train_decoder_in_two_processes_follows_one_process(upstream, tmp_path):
    # dropout 0: the transformer's dropout masks are drawn per process; token noise (0.1) and the
    # orders are drawn for the whole batch and stay
    sets = ("train_decoder.dropout=0", "train_decoder.log_every=2")
    stages = ("dataset", "sdf", "train_pvqvae", "encode")
    one = _train(upstream, tmp_path / "one", "train_decoder", stages, sets, 1)
    two = _train(upstream, tmp_path / "two", "train_decoder", stages, sets, 2)
    _same_training(one, two, ("loss", "val_ce", "val_accuracy", "train_ce"), "model.pt", rtol=1e-4)
