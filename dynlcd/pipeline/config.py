"""Settings of the seed 001 pipeline: :class:`~dynlcd.pipeline.config.PipelineConfig` and its named presets."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from dynlcd._presets import Presets
from dynlcd.verify import RansacConfig, TemporalConfig

__all__ = ["PipelineConfig", "PIPELINE_PRESETS", "CAMERA_SCALES"]

#: ``camera_scale`` names and the factor applied to the camera image.
CAMERA_SCALES = {"full": 1.0, "half": 0.5}


@dataclass(frozen=True)
class PipelineConfig:
    """Every setting of a run (stored in the run folder).

    Attributes
    ----------
    name : str
        Preset name (what ``--config`` selects).
    extractor : str
        :func:`dynlcd.features.get_extractor` name (``"alike-t"``, ``"builtin"``).
    top_k : int
        Keypoints per BEV image.
    bev : str
        :data:`dynlcd.bev.BEV_PRESETS` name.
    min_range : float
        Features closer than this to the sensor (m) are dropped: the ego
        vehicle's blind spot looks the same in every scan and would
        "verify" any pair with a zero translation.
    camera : int
        Camera for the image branch (2: colour, 0: grey); falls back to the other.
    suppressor : str
        :data:`dynlcd.dynamics.SUPPRESSOR_PRESETS` name.
    variant : str
        ``"none"``, ``"cross-path"``, ``"persistence"`` or ``"fused"``.
    n_clusters : int
        NetVLAD K.
    weighting : str
        ``"scale"`` (the paper's f~ = w f) or ``"contribution"``.
    vocab_frames : int
        Frames sampled to fit the NetVLAD centres when no vocabulary is given.
    k : int
        Retrieval candidates per query (also the list ``recall_at_top_k`` uses).
    exclusion : int
        Temporal exclusion window (frames).
    causal : bool
        Search only earlier frames.
    verify_top : int
        Candidates per query that get geometric verification.
    rotations : int
        Query BEV rotations tried when matching (360/rotations degree steps);
        BEV descriptors are not rotation invariant, and reverse loops need this.
    ransac : RansacConfig
        Thresholds in metres (BEV features are matched in sensor coordinates).
    temporal : TemporalConfig
    temporal_window : int
        Pool verified offsets of this many previous queries for the mode
        (0 = each query alone, the paper's literal reading).
    score : str
        Within-tier query score: ``"geometry"`` (the paper's: smaller
        translation = better, ``1 / (1 + ||t|| / geometry_scale)``),
        ``"inliers"`` or ``"similarity"``.
    geometry_scale : float
        Metres in the geometry score.
    seed : int
        RANSAC and vocabulary sampling.
    camera_scale : str
        ``"full"`` (the camera image as recorded) or ``"half"`` (resized to half
        width and height before the image branch: 4x fewer encoder pixels).
    alike_head : str
        ALIKE's descriptor head on the camera image: ``"dense"`` (every pixel,
        then sampled: ALIKE's own way) or ``"sparse"`` (only at the projected
        BEV keypoints, :class:`dynlcd.features.alike.Alike` ``head="sparse"``).
    rotation_search : str
        How the query's rotated BEV copies are made: ``"all"`` (every rotation
        of every query frame at extraction), ``"lazy"`` (every rotation, but only
        for frames that reach verification, when they do: the same checks as
        ``"all"``), or ``"odometry"`` (only the rotation nearest to the
        odometry's relative yaw of each verified pair; ``"lazy"`` when the
        features have no poses).
    """

    name: str = "fused"
    extractor: str = "alike-t"
    top_k: int = 500
    bev: str = "default"
    min_range: float = 4.0
    camera: int = 2
    suppressor: str = "default"
    variant: str = "fused"
    n_clusters: int = 16
    weighting: str = "scale"
    vocab_frames: int = 100
    k: int = 100
    exclusion: int = 50
    causal: bool = True
    verify_top: int = 5
    rotations: int = 8
    ransac: RansacConfig = field(default_factory=lambda: RansacConfig(threshold=0.8, min_inliers=25))
    temporal: TemporalConfig = field(default_factory=TemporalConfig)
    temporal_window: int = 0
    score: str = "geometry"
    geometry_scale: float = 4.0
    seed: int = 0
    camera_scale: str = "full"
    alike_head: str = "dense"
    rotation_search: str = "all"

    def __post_init__(self):
        if self.camera_scale not in CAMERA_SCALES:
            raise ValueError(f"camera_scale: expected one of {sorted(CAMERA_SCALES)}, got {self.camera_scale!r}")
        if self.alike_head not in ("dense", "sparse"):
            raise ValueError(f"alike_head: expected 'dense' or 'sparse', got {self.alike_head!r}")
        if self.rotation_search not in ("all", "lazy", "odometry"):
            raise ValueError(f"rotation_search: expected 'all', 'lazy' or 'odometry', got {self.rotation_search!r}")
        if self.variant not in ("none", "cross-path", "persistence", "fused"):
            raise ValueError(f"variant: expected none, cross-path, persistence or fused, got {self.variant!r}")
        if self.score not in ("geometry", "inliers", "similarity"):
            raise ValueError(f"score: expected geometry, inliers or similarity, got {self.score!r}")
        if self.rotations < 1 or self.verify_top < 0 or self.k < 1:
            raise ValueError("rotations >= 1, verify_top >= 0 and k >= 1 are required")
        if self.verify_top > self.k:
            raise ValueError(f"verify_top ({self.verify_top}) cannot exceed k ({self.k})")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PipelineConfig:
        d = dict(d)
        d["ransac"] = RansacConfig(**d["ransac"])
        d["temporal"] = TemporalConfig(**d["temporal"])
        return cls(**d)

    @classmethod
    def preset(cls, name: str, **overrides) -> PipelineConfig:
        """A named preset of :data:`PIPELINE_PRESETS`, with field overrides.

        Raises ``dynlcd._presets.UnknownPresetError`` (a ``ValueError``) for an unknown name.
        """
        return PIPELINE_PRESETS.get_conf(name, **overrides)


def _presets() -> dict[str, PipelineConfig]:
    base = PipelineConfig()
    out = {
        # the four rows of Table 3 (same everything but the cues)
        "baseline": replace(base, name="baseline", variant="none"),
        "cross-path": replace(base, name="cross-path", variant="cross-path"),
        "persistence": replace(base, name="persistence", variant="persistence"),
        "fused": base,
        # the other reading of the soft weights
        "fused-contribution": replace(base, name="fused-contribution", weighting="contribution"),
        # the tables' preset: the 45-degree grid, one rotation per pair from the poses' relative yaw (every
        # rotation without poses). 0 and 180 degrees alone reject KITTI 08's reverse loop (148 degrees: 20
        # inliers at 180, 98 at 225), and every rotation of every pair costs four times the checks
        "town": replace(base, name="town", rotation_search="odometry"),
        "town-baseline": replace(base, name="town-baseline", variant="none", rotation_search="odometry"),
        # no weights needed (the built-in extractor), fewer rotations: quick runs
        "fast": replace(base, name="fast", extractor="builtin", rotations=4, top_k=300),
        # real time (issue 17): the same detector, cheaper where it costs least accuracy. The sparse head
        # alone gives the dense features at integer pixels (cosine > 0.999 between them)
        "fused-sparse": replace(base, name="fused-sparse", alike_head="sparse", rotation_search="lazy"),
        # + half-resolution camera, one rotation per pair from the odometry yaw
        "fused-realtime": replace(base, name="fused-realtime", alike_head="sparse", camera_scale="half",
                                  rotation_search="odometry"),
        # the same on the "town" preset (the seed-001 tables' settings): half camera and the sparse head
        "town-realtime": replace(base, name="town-realtime", alike_head="sparse", camera_scale="half",
                                 rotation_search="odometry"),
    }
    return out


#: Named configurations for ``dynlcd run --config NAME``.
PIPELINE_PRESETS: Presets[PipelineConfig] = Presets("pipeline", _presets())
