"""Artifact manifests (DESIGN.md): what ran, with which parameters and inputs, and what failed.

Every artifact folder carries `manifest.json`. A stage computes the manifest it *would* write
(`expected_fingerprint`) and skips work when an existing manifest has the same fingerprint; a
changed parameter, input or builder version gives a different fingerprint and is never silently
reused.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from flowdrive_pipeline import __version__, atomic
from flowdrive_pipeline.errors import DataError

MANIFEST_NAME = "manifest.json"
FORMAT_VERSION = 1


def stable_hash(obj: Any, length: int = 12) -> str:
    """Hash of a JSON-serialisable object, independent of dict order."""
    text = json.dumps(obj, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def file_hash(path: str | Path, length: int = 12) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:length]


@dataclass
class Manifest:
    """The record written beside an artifact."""

    stage: str
    params: dict[str, Any]
    inputs: dict[str, str] = field(default_factory=dict)  # input name -> its fingerprint
    builder_version: str = "1"
    counts: dict[str, int] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)  # item id -> reason
    extra: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    code_version: str = __version__
    created: str = ""

    @property
    def fingerprint(self) -> str:
        """Identity of the work: stage, parameters, inputs and builder version."""
        return stable_hash(
            {
                "stage": self.stage,
                "params": self.params,
                "inputs": self.inputs,
                "builder_version": self.builder_version,
                "format_version": self.format_version,
            }
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "format_version": self.format_version,
            "stage": self.stage,
            "params": self.params,
            "inputs": self.inputs,
            "builder_version": self.builder_version,
            "code_version": self.code_version,
            "fingerprint": self.fingerprint,
            "counts": self.counts,
            "failures": self.failures,
            "extra": self.extra,
            "created": self.created,
        }

    def write(self, folder: str | Path) -> Path:
        self.created = datetime.now(UTC).isoformat(timespec="seconds")
        path = Path(folder) / MANIFEST_NAME
        atomic.write_json(path, self.to_dict())
        return path


def read_manifest(folder: str | Path) -> Manifest | None:
    """The manifest in `folder`, or None when there is none yet."""
    path = Path(folder) / MANIFEST_NAME
    if not path.exists():
        return None
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(path, f"manifest is not valid JSON ({exc.msg})") from exc
    if raw.get("format_version") != FORMAT_VERSION:
        raise DataError(
            path,
            f"manifest format {raw.get('format_version')} is not {FORMAT_VERSION}; "
            "delete the folder and rerun the stage to rebuild it",
        )
    return Manifest(
        stage=raw["stage"],
        params=raw["params"],
        inputs=raw.get("inputs", {}),
        builder_version=raw.get("builder_version", "1"),
        counts=raw.get("counts", {}),
        failures=raw.get("failures", {}),
        extra=raw.get("extra", {}),
        code_version=raw.get("code_version", ""),
        created=raw.get("created", ""),
    )


def is_up_to_date(folder: str | Path, expected: Manifest) -> bool:
    """True when `folder` holds a complete artifact made with exactly `expected`'s settings."""
    existing = read_manifest(folder)
    return existing is not None and existing.fingerprint == expected.fingerprint


def manifest_fingerprint(folder: str | Path) -> str:
    """The fingerprint of an input artifact, for the `inputs` of a downstream manifest."""
    existing = read_manifest(folder)
    if existing is None:
        raise DataError(Path(folder) / MANIFEST_NAME, "missing: run the stage that makes it first")
    return existing.fingerprint
