from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable

import numpy as np
import pytest

from flowdrive_pipeline.cache.builder import SampleBuilder
from flowdrive_pipeline.cache.dataset import CacheDataset
from flowdrive_pipeline.cache.stage import CacheConfig, run_cache
from flowdrive_pipeline.cache.store import CacheStore
from flowdrive_pipeline.cache.verify import verify_cache
from flowdrive_pipeline.errors import ConfigError, DataError, StageFailed
from flowdrive_pipeline.navsim.scene import EgoStatus, Scene
from flowdrive_pipeline.workspace import Workspace

World = Callable[[int], list[Scene]]
CONFIG = CacheConfig(split="navtrain", shard_size=2, flush_every=2, backend="serial",
                     metric_cache=False)


class SimulatedKillError(Exception):
    pass


def _all_arrays(workspace: Workspace) -> dict[str, np.ndarray]:
    arrays = CacheStore(workspace.cache_dir("navtrain")).arrays()
    return {k: np.asarray(v[:]) for k, v in arrays.items()}


def test_cache_writes_every_sample_and_second_run_is_a_noop(workspace: Workspace,
                                                           tiny_world: World) -> None:
    scenes = tiny_world(5)
    result = run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    assert not result.skipped and result.computed == 5
    assert result.manifest.counts == {"scenes": 5, "valid": 5, "failed": 0}
    store = CacheStore(workspace.cache_dir("navtrain"))
    assert store.tokens() == [s.token for s in scenes]
    assert store.valid().all()
    direct = SampleBuilder(workspace, metric_cache=False)(scenes[3]).arrays
    stored = store.read_row(3)
    for name, value in direct.items():
        np.testing.assert_array_equal(stored[name], value, err_msg=name)
    # 5 rows in shards of 2 -> 3 shard files for camera
    assert len(list((store.folder / "features.zarr" / "camera" / "c").rglob("*"))) >= 3
    again = run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    assert again.skipped and again.computed == 0


def test_interrupted_run_resumes_to_the_same_arrays(workspace: Workspace,
                                                    tiny_world: World) -> None:
    scenes = tiny_world(5)
    run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    clean = _all_arrays(workspace)
    shutil.rmtree(workspace.cache_dir("navtrain"))

    def crash(written: int) -> None:
        raise SimulatedKillError(f"killed after {written}")

    with pytest.raises(SimulatedKillError):
        run_cache(CONFIG, workspace, scenes=scenes, on_flush=crash, progress=False)
    assert CacheStore(workspace.cache_dir("navtrain")).valid().sum() == 2
    with pytest.raises(DataError, match="missing or incomplete"):
        CacheDataset(workspace, "navtrain")
    resumed = run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    assert resumed.computed == 3  # only what was missing
    for name, value in _all_arrays(workspace).items():
        np.testing.assert_array_equal(value, clean[name], err_msg=name)


def test_changed_parameter_rebuilds(workspace: Workspace, tiny_world: World) -> None:
    scenes = tiny_world(2)
    run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    other = run_cache(dataclasses.replace(CONFIG, shard_size=4), workspace, scenes=scenes,
                      progress=False)
    assert not other.skipped and other.computed == 2


def test_jpeg_camera_is_opt_in_close_and_recorded(workspace: Workspace,
                                                 tiny_world: World) -> None:
    scenes = tiny_world(2)
    config = dataclasses.replace(CONFIG, camera_codec="jpeg", camera_level=95)
    result = run_cache(config, workspace, scenes=scenes, progress=False)
    assert result.manifest.params["camera_codec"] == "jpeg"
    assert "jpeg (level 95)" in result.manifest.extra["camera"]
    direct = SampleBuilder(workspace, metric_cache=False)(scenes[0]).arrays["camera"]
    stored = CacheStore(workspace.cache_dir("navtrain")).read_row(0)["camera"]
    assert np.abs(stored.astype(int) - direct).mean() < 3.0  # lossy, but close
    lossless = run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    assert not lossless.skipped  # the codec is part of the fingerprint


@pytest.mark.parametrize("codec,level", [("png", 1), ("webp-lossless", 9), ("jpeg", 101)])
def test_bad_camera_codec_is_a_config_error(codec: str, level: int) -> None:
    with pytest.raises(ConfigError, match="camera_codec"):
        CacheConfig(camera_codec=codec, camera_level=level).validate()


def _corrupt_inputs(workspace: Workspace, scenes: list[Scene]) -> list[Scene]:
    blobs = workspace.sensor_blobs_dir("trainval")
    (blobs / scenes[1].current.cameras["CAM_F0"].data_path).unlink()
    pcd = blobs / scenes[2].current.lidar_path
    pcd.write_bytes(pcd.read_bytes()[:-300])
    frames = list(scenes[3].frames)
    bad = frames[6]
    nan_ego = EgoStatus(np.array([np.nan, 0.0, 0.0]), bad.ego.velocity, bad.ego.acceleration,
                        bad.ego.driving_command)
    frames[6] = dataclasses.replace(bad, ego=nan_ego)
    return [*scenes[:3], dataclasses.replace(scenes[3], frames=tuple(frames)), *scenes[4:]]


def test_corrupt_inputs_are_recorded_failures(workspace: Workspace, tiny_world: World) -> None:
    scenes = _corrupt_inputs(workspace, tiny_world(5))
    with pytest.raises(StageFailed, match="3/5"):
        run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    result = run_cache(dataclasses.replace(CONFIG, max_failure_rate=0.7), workspace, scenes=scenes,
                       progress=False)
    failures = result.manifest.failures
    assert set(failures) == {scenes[i].token for i in (1, 2, 3)}
    assert "CAM_F0" in failures[scenes[1].token] and "not found" in failures[scenes[1].token]
    assert "truncated" in failures[scenes[2].token]
    assert "non-finite ego pose" in failures[scenes[3].token]
    valid = CacheStore(workspace.cache_dir("navtrain")).valid()
    np.testing.assert_array_equal(valid, [True, False, False, False, True])
    dataset = CacheDataset(workspace, "navtrain")
    assert [dataset[i]["token"] for i in range(len(dataset))] == [scenes[0].token, scenes[4].token]


def test_verify_reports_and_repairs_a_corrupt_shard(workspace: Workspace,
                                                    tiny_world: World) -> None:
    scenes = tiny_world(4)
    run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    assert verify_cache(workspace, "navtrain", progress=False) == {}
    camera = workspace.cache_dir("navtrain") / "features.zarr" / "camera"
    shard = camera / "c" / "1" / "0" / "0" / "0"  # rows 2..3
    data = bytearray(shard.read_bytes())
    data[100:400] = bytes(300)  # zero bytes inside the first chunk of rows 2..3
    shard.write_bytes(bytes(data))
    corrupt = verify_cache(workspace, "navtrain", progress=False)
    assert set(corrupt) == {scenes[2].token}
    assert "unreadable" in corrupt[scenes[2].token]
    repaired = run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    assert repaired.computed == 1
    assert verify_cache(workspace, "navtrain", progress=False) == {}


def test_dataset_types_and_shapes(workspace: Workspace, tiny_world: World) -> None:
    scenes = tiny_world(2)
    run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    sample = CacheDataset(workspace, "navtrain")[1]
    expected = {
        "camera": ((3, 256, 1024), "torch.uint8"), "lidar_bev": ((1, 256, 256), "torch.float32"),
        "status": ((8,), "torch.float32"), "trajectory": ((8, 3), "torch.float32"),
        "agent_states": ((30, 5), "torch.float32"), "agent_labels": ((30,), "torch.bool"),
        "bev_semantic": ((128, 256), "torch.int64"),
    }
    for name, (shape, dtype) in expected.items():
        assert tuple(sample[name].shape) == shape and str(sample[name].dtype) == dtype, name
    assert sample["token"] == scenes[1].token
    assert float(sample["lidar_bev"].min()) >= 0.0 and float(sample["lidar_bev"].max()) <= 1.0
    assert float(sample["lidar_bev"].max()) > 0.0
    np.testing.assert_allclose(sample["trajectory"][:, 0].numpy(), 2.5 * np.arange(1, 9))


def test_dataset_in_dataloader_workers(workspace: Workspace, tiny_world: World) -> None:
    from torch.utils.data import DataLoader

    scenes = tiny_world(3)
    run_cache(CONFIG, workspace, scenes=scenes, progress=False)
    dataset = CacheDataset(workspace, "navtrain")
    first = dataset[0]["camera"]  # opened in the parent before the workers fork
    loader = DataLoader(dataset, batch_size=2, num_workers=2)
    batches = list(loader)
    tokens = [t for b in batches for t in b["token"]]
    assert tokens == [s.token for s in scenes]
    assert tuple(batches[0]["camera"].shape) == (2, 3, 256, 1024)
    assert (batches[0]["camera"][0] == first).all()
