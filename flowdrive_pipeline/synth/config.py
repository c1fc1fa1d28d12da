"""`flowdrive synth` configuration (defaults in stages/synth.toml)."""

from __future__ import annotations

from dataclasses import dataclass

from flowdrive_pipeline.config import check_numbers
from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.navsim.scene import CAMERA_NAMES, NUM_FUTURE_FRAMES, NUM_HISTORY_FRAMES

MIN_FRAMES = NUM_HISTORY_FRAMES + NUM_FUTURE_FRAMES  # one scene


@dataclass
class SynthConfig:
    logs: int = 24  # number of logs (one ego drive each)
    seed: int = 0  # the world is a pure function of the parameters and this seed
    frames_per_log: int = 60  # 2 Hz frames per log (60 = 30 s, 47 scenes)
    test_fraction: float = 0.2  # share of logs in the `test` data split (navtest)
    width: int = 640  # camera image size (px)
    height: int = 360
    cameras: str = "CAM_L0,CAM_F0,CAM_R0"  # cameras rendered (all 8 are listed in the logs)
    lidar: bool = True  # write MergedPointCloud .pcd files
    preview: int = 0  # scene previews written to raw/previews/
    workers: int = 0  # worker processes (0: all cores)
    max_failure_rate: float = 0.0  # share of logs that may fail before the stage fails

    @property
    def camera_list(self) -> tuple[str, ...]:
        return tuple(c.strip() for c in self.cameras.split(",") if c.strip())

    def validate(self) -> None:
        check_numbers(self, "synth", non_negative=("seed",))
        if self.logs < 1:
            raise ConfigError(f"--logs must be >= 1, got {self.logs}")
        if self.frames_per_log < MIN_FRAMES:
            raise ConfigError(
                f"--frames-per-log must be >= {MIN_FRAMES} (one scene), got {self.frames_per_log}"
            )
        if not 0.0 <= self.test_fraction < 1.0:
            raise ConfigError(f"--test-fraction must be in [0, 1), got {self.test_fraction}")
        if self.width < 16 or self.height < 16:
            raise ConfigError(
                f"camera resolution {self.width}x{self.height} is too small (min 16x16)"
            )
        unknown = [c for c in self.camera_list if c not in CAMERA_NAMES]
        if unknown:
            raise ConfigError(
                f"--cameras: unknown camera(s) {unknown}; choose from {', '.join(CAMERA_NAMES)}"
            )
        if self.preview < 0 or self.workers < 0:
            raise ConfigError("--preview and --workers must be >= 0")
        if not 0.0 <= self.max_failure_rate <= 1.0:
            raise ConfigError(f"max_failure_rate must be in [0, 1], got {self.max_failure_rate}")
