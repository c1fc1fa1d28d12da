"""Scene previews read back through the NAVSIM reader (what every later stage sees)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.maps import load_map
from flowdrive_pipeline.navsim.scene import Scene
from flowdrive_pipeline.navsim.sensors import read_camera
from flowdrive_pipeline.navsim.splits import load_scenes, scene_index, split_sources
from flowdrive_pipeline.workspace import Workspace

# The front strip (what TransFuser sees, where the signal heads ahead show); the other five
# cameras only when none of these was rendered.
PREVIEW_CAMERAS = ("CAM_L0", "CAM_F0", "CAM_R0")


def scene_images(workspace: Workspace, scene: Scene) -> dict[str, np.ndarray]:
    """The current frame's front camera images that exist on disk (else any that exist)."""
    blobs = workspace.sensor_blobs_dir(scene.data_split)
    on_disk = {name: blobs / cam.data_path for name, cam in scene.current.cameras.items()
               if (blobs / cam.data_path).is_file()}
    front = {name: path for name, path in on_disk.items() if name in PREVIEW_CAMERAS}
    return {name: read_camera(path) for name, path in (front or on_disk).items()}


def render_preview(workspace: Workspace, scene: Scene, path: Path) -> Path:
    from flowdrive_pipeline.synth.output.scene_figure import write_scene_preview

    write_scene_preview(
        path, scene, load_map(workspace, scene.map_name), scene_images(workspace, scene)
    )
    return path


def split_names(workspace: Workspace) -> list[str]:
    """Every split name --split can take (splits.split_sources), navtest and navtrain first."""
    names = set(split_sources(workspace))
    first = [n for n in ("navtest", "navtrain") if n in names]
    return first + sorted(names - set(first))


def find_scene(workspace: Workspace, token: str, split: str | None = None) -> Scene:
    """The scene `token` of `split`, or of the first split that holds it when none is given."""
    names = [split] if split is not None else split_names(workspace)
    for name in names:
        try:
            # searching: a split whose logs are unreadable or absent here is passed over
            lenient = {} if split is None else None
            scenes = scene_index(load_scenes(workspace, name, progress=False, failures=lenient))
        except DataError:
            if split is not None:
                raise
            continue  # a split whose logs this workspace does not hold
        if token in scenes:
            return scenes[token]
    where = f"split {split}" if split is not None else f"any split ({', '.join(names)})"
    raise DataError(workspace.raw, f"no scene with token {token!r} in {where}")


def preview_scene(workspace: Workspace, split: str | None, token: str, path: Path) -> Path:
    return render_preview(workspace, find_scene(workspace, token, split), path)


def write_previews(workspace: Workspace, count: int) -> list[Path]:
    """Previews of `count` scenes spread over navtest then navtrain, in raw/previews/."""
    out = []
    for split in ("navtest", "navtrain"):
        scenes = load_scenes(workspace, split, progress=False)
        step = max(1, len(scenes) // max(count - len(out), 1))
        for scene in scenes[::step][: count - len(out)]:
            out.append(
                render_preview(workspace, scene, workspace.raw / "previews" / f"{scene.token}.png")
            )
        if len(out) >= count:
            break
    return out
