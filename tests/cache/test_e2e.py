"""End to end on a tiny generated world: `flowdrive cache`, `anchors --k 20`, `fields` through
the CLI, their no-op reruns, a second fields parameter set, and corrupt raw inputs."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from flowdrive_pipeline.anchors.command import anchors
from flowdrive_pipeline.cache.command import cache
from flowdrive_pipeline.cache.dataset import CacheDataset
from flowdrive_pipeline.cache.store import CacheStore
from flowdrive_pipeline.fields.command import fields
from flowdrive_pipeline.manifest import read_manifest
from flowdrive_pipeline.workspace import Workspace

pytestmark = pytest.mark.slow


def _app() -> typer.Typer:
    app = typer.Typer()
    for name, fn in (("cache", cache), ("anchors", anchors), ("fields", fields)):
        app.command(name)(fn)
    return app


def _run(*args: str) -> str:
    result = CliRunner().invoke(_app(), list(args))
    assert result.exit_code == 0, result.output + repr(result.exception)
    return result.output


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """1 log of 33 frames -> 20 navtrain scenes, small cameras."""
    from flowdrive_pipeline.synth.stage import SynthConfig, run_synth

    root = tmp_path_factory.mktemp("world") / "data"
    run_synth(SynthConfig(logs=1, frames_per_log=33, test_fraction=0.0, width=192, height=108,
                          workers=1), Workspace.at(root))
    return root


def test_stages_through_the_cli(world: Path, tmp_path: Path) -> None:
    ws_root = tmp_path / "data"
    shutil.copytree(world, ws_root)
    w = ["-w", str(ws_root)]
    ws = Workspace.at(ws_root)
    assert "20/20 valid" in _run("cache", *w)
    assert "up to date" in _run("cache", *w)
    assert "0 corrupt" in _run("cache", "--verify", *w)
    bad = CliRunner().invoke(_app(), ["cache", *w, "--camera-codec", "png"])
    assert bad.exit_code != 0 and "camera_codec" in str(bad.exception)
    assert "up to date" in _run("cache", *w)  # the refused run changed nothing
    assert "k=20: 20 GT" in _run("anchors", "--k", "20", *w)
    assert np.load(ws.anchors_dir(20) / "anchors.npy").shape == (20, 8, 2)
    assert "up to date" in _run("anchors", "--k", "20", *w)
    out = _run("fields", *w)
    first = out.split("fields ")[1].split(":")[0]
    assert first.startswith("navtrain-s10-e1-kl1-kn10-")
    assert "up to date" in _run("fields", *w)
    before = {p: p.stat().st_mtime_ns for p in ws.fields_dir(first).rglob("*") if p.is_file()}
    second = _run("fields", "--sigma", "20", *w).split("fields ")[1].split(":")[0]
    assert second != first and second.startswith("navtrain-s20-")
    assert before == {p: p.stat().st_mtime_ns for p in ws.fields_dir(first).rglob("*")
                      if p.is_file()}
    token = CacheStore(ws.cache_dir("navtrain")).tokens()[4]
    assert "preview ->" in _run("fields", "--preview", token, *w)
    assert (ws.fields_dir(first) / "preview" / f"{token}.png").stat().st_size > 10_000
    dataset = CacheDataset(ws, "navtrain", fields=first)
    sample = dataset[4]
    assert sample["token"] == token and tuple(sample["u_lane"].shape) == (128, 128)
    assert (ws.metric_cache_dir("navtrain")).is_dir()


def _corrupt(root: Path) -> None:
    """Delete one F0 image, truncate one .pcd, NaN the last frame's pose (only the last
    scene, frames 19..32, contains it)."""
    blobs = root / "raw" / "sensor_blobs" / "trainval"
    (log_dir,) = [p for p in blobs.iterdir() if p.is_dir()]
    sorted((log_dir / "CAM_F0").glob("*.jpg"))[5].unlink()
    pcd = sorted((log_dir / "MergedPointCloud").glob("*.pcd"))[8]
    pcd.write_bytes(pcd.read_bytes()[: pcd.stat().st_size // 2])
    (log,) = (root / "raw" / "navsim_logs" / "trainval").glob("*.pkl")
    frames = pickle.loads(log.read_bytes())  # noqa: S301 - our own generated file
    frames[-1]["ego2global_translation"] = np.array([np.nan, 0.0, 0.0])
    log.write_bytes(pickle.dumps(frames))


def test_corrupt_raw_inputs_become_recorded_failures(world: Path, tmp_path: Path) -> None:
    ws_root = tmp_path / "data"
    shutil.copytree(world, ws_root)
    _corrupt(ws_root)
    w = ["-w", str(ws_root), "--no-metric-cache", "--backend", "serial"]
    out = _run("cache", "--max-failure-rate", "0.5", *w)
    manifest = read_manifest(Workspace.at(ws_root).cache_dir("navtrain"))
    assert manifest is not None
    reasons = list(manifest.failures.values())
    assert manifest.counts["failed"] == len(reasons) >= 3, out
    assert any("camera image not found" in r for r in reasons)
    assert any("truncated" in r for r in reasons)
    assert any("non-finite ego pose" in r for r in reasons)
    valid = CacheStore(Workspace.at(ws_root).cache_dir("navtrain")).valid()
    assert valid.sum() == 20 - len(reasons)
    dataset = CacheDataset(Workspace.at(ws_root), "navtrain")
    assert len(dataset) == valid.sum()
    assert not set(manifest.failures) & {dataset[i]["token"] for i in range(len(dataset))}
