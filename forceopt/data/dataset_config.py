"""What a dataset records about how it was made: ``synthetic/config.json`` (a forceopt extension).

The authors' release has no such file; their camera and gravity are the DatasetForce defaults
(:data:`forceopt.geometry.camera.DATASETFORCE_CAMERA`, :func:`forceopt.sim.base.default_gravity`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from forceopt.conventions import UNRECORDED_FORCE_FRAME
from forceopt.errors import ForceoptError
from forceopt.geometry.camera import DATASETFORCE_CAMERA, Camera
from forceopt.sim.base import CompatConfig, SimConfig, default_gravity


@dataclass(frozen=True)
class DatasetConfig:
    """Camera, gravity and provenance of a dataset.

    Attributes:
        camera: the camera the keypoints were annotated with (1920x1080).
        gravity: (3,) m/s², world (camera) frame.
        sim: the simulation settings the ground truth was made with (its ``force_frame`` included),
            or None (the authors' release: see :attr:`forceopt.data.datasetforce.DatasetForce.sim_config`).
        generator: the generator's resolved configuration (JSON-serialisable, opaque to the reader).
    """

    camera: Camera = DATASETFORCE_CAMERA
    gravity: tuple[float, float, float] = field(default_factory=default_gravity)
    sim: SimConfig | None = None
    generator: dict = field(default_factory=dict)

    def __post_init__(self):
        g = np.asarray(self.gravity, float)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise ForceoptError(f"dataset config: gravity must be 3 finite numbers, got {self.gravity!r}")
        object.__setattr__(self, "gravity", tuple(float(x) for x in g))

    def to_dict(self) -> dict:
        return {
            "camera": self.camera.to_dict(),
            "gravity": list(self.gravity),
            "sim": None if self.sim is None else dataclasses.asdict(self.sim),
            "generator": self.generator,
        }

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "dataset config") -> DatasetConfig:
        """Inverse of :meth:`to_dict`; ``camera``/``sim`` may also be given as dataclasses. Unknown keys
        are rejected (a typo must not silently fall back to a default)."""
        if not isinstance(d, Mapping):
            raise ForceoptError(f"{where}: expected a JSON object, got {type(d).__name__}")
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ForceoptError(f"{where}: unknown keys {sorted(unknown)}")
        kw = {}
        try:
            if d.get("camera") is not None:
                cam = d["camera"]
                kw["camera"] = cam if isinstance(cam, Camera) else Camera.from_dict(dict(cam))
            if d.get("gravity") is not None:
                kw["gravity"] = tuple(d["gravity"])
            if d.get("sim") is not None:
                kw["sim"] = _sim_from(d["sim"])
            if d.get("generator") is not None:
                kw["generator"] = dict(d["generator"])
        except (TypeError, ValueError) as e:
            raise ForceoptError(f"{where}: {e}") from None
        return cls(**kw)


def _sim_from(sim) -> SimConfig:
    if isinstance(sim, SimConfig):
        return sim
    sim = dict(sim)
    # Written before the frame was recorded: world-frame data, whatever SimConfig's default.
    sim.setdefault("force_frame", UNRECORDED_FORCE_FRAME)
    if sim.get("gravity") is not None:
        sim["gravity"] = tuple(sim["gravity"])
    if sim.get("compat") is not None:
        sim["compat"] = CompatConfig(**sim["compat"])
    return SimConfig(**sim)
