"""The stages' settings, each "everything that decides an output's bytes" (written to the
output's manifest): PointParams (build-objaverse, build-3dfront, build-scenes), ViewParams
(render-views), DemoParams (collect-demos), ImportParams (import-rlbench), ExportParams (export
lerobot)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Literal

from mvpdata import contract
from mvpdata.configs.fields import check_ranges, setting

#: the version of what the stages' settings put in an output's identity (`identity()` below): an
#: output whose manifest holds another identity is one made with other settings, so a change here
#: that is not a change of what a stage computes (a renamed field) must keep the dicts as they are
#: (tests/configs/test_identities.py pins them to the committed manifests) or bump this
IDENTITY_VERSION = 1


@dataclass(frozen=True)
class PointParams:
    """Everything that decides a point store's bytes (written to the manifest)."""

    points: int = setting(20000, min=1, help="Points sampled per object.")
    seed: int = setting(0, help="Seeds every draw (sampling, yaw, scale, the selection's sample).")
    fill: float = setting(0.8, min=0, min_open=True, max=1, help="Longest side of an object as a fraction of the 1 m workspace.")
    random_yaw: bool = setting(False, help="Rotate each object by a random yaw drawn from (seed, uid).")
    scale_jitter: float = setting(0.0, min=0, max=1, max_open=True, help="Scale each object by U(1-j, 1+j), drawn from (seed, uid).")
    voxel_size: float | None = setting(None, min=0, min_open=True, help="Open3D voxel down-sampling, in metres (after normalising).")
    min_faces: int = setting(2, min=1, help="Reject objects with fewer triangles.")
    max_faces: int = setting(2_000_000, min=1, help="Reject objects with more triangles.")
    require_texture: bool = setting(False, help="Reject objects without a texture.")
    objects_per_shard: int = setting(32, min=1, help="Objects per zarr shard (one worker task).")

    def identity(self) -> dict:
        """What these settings put in a point store's identity (IDENTITY_VERSION)."""
        return asdict(self)

    def __post_init__(self):
        check_ranges(self)  # each field's range, as the command line checks it
        if self.min_faces > self.max_faces:
            raise ValueError(f"--min-faces {self.min_faces} exceeds --max-faces {self.max_faces}")


#: a views store of up to this many samples keeps 16 samples a shard (its files number at most
#: ~1,000 whatever the shard, and small units keep the bar and the workers busy)
SMALL_VIEWS_STORE = 8192


def auto_samples_per_shard(n_samples: int) -> int:
    """The default samples a zarr shard (and a work unit) of a views store of n_samples samples:
    16 up to SMALL_VIEWS_STORE; past it, the power of two nearest n_samples / 8192 (about 8,192
    shards, so a folder of the flat-keyed store holds under ~10K files) clamped to 64..1,024, so
    that a store is at most 3/64 = 0.047 files a sample (rgb, depth, xyz) and a shard of 220 px
    samples stays within zarr's recommended 100 MB-1 GB (1,024 x 5 views x 145 KB of rgb)."""
    if n_samples <= SMALL_VIEWS_STORE:
        return 16
    return min(1024, max(64, 2 ** round(math.log2(n_samples / 8192))))


@dataclass(frozen=True)
class ViewParams:
    """Everything that decides a views store's bytes."""

    image_size: int = setting(contract.IMAGE_SIZE, min=1, help="Pixels per side (RVT-1: 220).")
    views: tuple[str, ...] = setting(contract.VIEWS, help="Comma-separated views, in tensor order.")
    renders: int = setting(1, min=1, help="Augmented renders per object (or scene).")
    seed: int = setting(0, help="Seeds each render's augmentation, drawn from (seed, uid, k).")
    objects_per_scene: int = setting(1, min=1, help="M > 1 places M objects on a table plane per sample (tabletop-like).")
    yaw: bool = setting(True, help="A random yaw per render.")
    scale_min: float = setting(0.75, min=0, min_open=True, help="Object scale augmentation, lower end.")
    scale_max: float = setting(1.0, min=0, min_open=True, help="Object scale augmentation, upper end.")
    table_points: int = setting(20000, min=0, help="Points on the table plane of a scene.")
    xyz_mode: contract.XyzMode = setting(
        "depth", flag="xyz", help="depth: xyz channels recomputed from stored depth (compact); composite: store "
                                  "RVT's composited xyz as float16 (about 4x larger).")
    samples_per_shard: int | None = setting(
        None, min=1, help="Samples per zarr shard (one worker task); default: 16 up to 8,192 samples, then about "
                          "8,192 shards a store of 64 to 1,024 samples each (auto_samples_per_shard).")
    keep_pose: bool = setting(False, help="No augmentation: render clouds where they are (robot scenes).")

    def identity(self) -> dict:
        """What these settings put in a views store's identity (IDENTITY_VERSION): samples_per_shard
        as resolved (for_samples), so that a store keeps the identity it had when 16 was fixed."""
        return {**asdict(self), "views": list(self.views)}

    def for_samples(self, n_samples: int) -> "ViewParams":
        """These settings with samples_per_shard resolved for a store of n_samples samples (the whole
        plan's, not a --shard slice's, so that every task of an array and merge agree)."""
        if self.samples_per_shard is not None:
            return self
        return replace(self, samples_per_shard=auto_samples_per_shard(n_samples))

    def __post_init__(self):
        check_ranges(self)
        if not self.views or len(set(self.views)) != len(self.views):
            raise ValueError(f"--views {','.join(self.views)}: give each view once")
        unknown = [v for v in self.views if v not in contract.VIEW_AXES]
        if unknown:  # an error now, before any work
            raise ValueError(f"--views: unknown view(s) {unknown}; known: {contract.VIEWS}")
        if not 0 < self.scale_min <= self.scale_max:
            raise ValueError(f"need 0 < --scale-min <= --scale-max (got {self.scale_min}, {self.scale_max})")


@dataclass(frozen=True)
class DemoParams:
    """Everything that decides a demos store's bytes."""

    episodes: int = setting(20, min=1, help="Episodes per task.")
    seed: int = setting(0, help="With the split, seeds every episode (sim.episode.episode_seed).")
    split: contract.Split = setting(
        "train", help="train, val or test: each derives its own episode seeds (demonstrations train on train).")
    camera_every: int = setting(10, min=1, help="Render the cameras every Nth frame (and at keyframes).")
    max_retries: int = setting(5, min=0, help="Retries of a failed expert episode, with the next seed.")
    image_size: int = setting(128, min=1, option=False)  # the cameras' pixels (RLBench's 128)
    robot_visuals: Literal["lowpoly", "full"] = setting(
        "lowpoly", help="The Panda's visual meshes in camera images: decimated (faster frames) or pybullet_data's.")
    perturb: str | None = setting(
        None, help="A COLOSSEUM factor (mo_color, ro_color, mo_texture, ro_texture, mo_size, ro_size, light_color, "
                   "table_color, table_texture, distractor, background_texture, camera_pose) or all_mixed.")
    detours: int = setting(0, min=0, help="The expert first makes 0 to N extra waypoints (drawn per episode), so "
                                          "that its grasp's keyframe index varies: the time input stops telling "
                                          "when to grasp. The scenes are unchanged.")

    def identity(self) -> dict:
        """What these settings put in a demos store's identity (IDENTITY_VERSION); detours only when
        used, so that stores made before it existed keep theirs."""
        d = asdict(self)
        if not self.detours:
            del d["detours"]
        return d

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class ImportParams:
    """Everything besides the files that decides the store's bytes."""

    cameras: tuple[str, ...] = setting(contract.DEMO_CAMERAS, help="Comma-separated RLBench cameras to keep, in store "
                                       "order (RLBench's: front, left_shoulder, right_shoulder, wrist, overhead).")
    camera_every: int = setting(1, min=1, help="Keep the cameras of every Nth frame (and of every keyframe); RLBench records all.")
    seed: int = setting(0, help="Picks each episode's instruction among its variation's.")

    def identity(self) -> dict:
        """What these settings put in an imported store's identity (IDENTITY_VERSION)."""
        return {**asdict(self), "cameras": list(self.cameras)}

    def __post_init__(self):
        check_ranges(self)
        if not self.cameras:
            raise ValueError("--cameras: name at least one camera")
        bad = [c for c in self.cameras if c not in contract.RLBENCH_CAMERAS]
        if bad:
            raise ValueError(f"--cameras {', '.join(bad)}: RLBench's cameras are {', '.join(contract.RLBENCH_CAMERAS)}")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError("--cameras names a camera more than once")


#: LeRobot's codec names (video_utils VALID_VIDEO_CODECS) -> the encoder PyAV opens.
CODECS = {"libsvtav1": "libsvtav1", "h264": "libx264"}
VideoCodec = Literal["libsvtav1", "h264"]  # CODECS' keys (a test holds them equal)
#: the canonical names get_video_info records
CANONICAL = {"libsvtav1": "av1", "h264": "h264"}


@dataclass(frozen=True)
class ExportParams:
    """Everything that decides an export's bytes besides the store."""

    fps: int = setting(10, min=1, help="Frames per second in the videos and timestamps.")
    cameras: tuple[str, ...] | None = setting(None, help="Comma-separated cameras to export as videos [all of the store's].")
    episodes: tuple[int, ...] | None = setting(
        None, help="Store episode indices to export, e.g. 0,3,5-9 [every successful one].")
    vcodec: VideoCodec = setting("libsvtav1", help="Video codec (LeRobot's default: libsvtav1, i.e. AV1).")
    crf: int = setting(30, min=0, max=63, help="Video quality (LeRobot's: 30).")
    robot_type: str = setting("panda", option=False)

    def identity(self) -> dict:
        """What these settings put in an export's identity (IDENTITY_VERSION)."""
        return asdict(self)

    def __post_init__(self):
        check_ranges(self)
        for name, values in (("cameras", self.cameras), ("episodes", self.episodes)):
            if values is not None:
                twice = sorted({v for v in values if list(values).count(v) > 1}, key=str)
                if twice:
                    raise ValueError(f"--{name} names {', '.join(map(str, twice))} more than once")
                if not values:
                    raise ValueError(f"--{name}: name at least one")
        if self.episodes is not None and any(isinstance(e, bool) or not isinstance(e, int) or e < 0
                                             for e in self.episodes):
            raise ValueError(f"--episodes: store episode indices are whole numbers from 0 (got {list(self.episodes)})")


@dataclass(frozen=True)
class Selection:
    """Which annotated Objaverse objects build-objaverse keeps. None or False: no rule."""

    licenses: tuple[str, ...] | None = setting(None, option=False)  # set from build-objaverse's --license
    min_faces: int | None = setting(None, min=0, flag="min-face-count",
                                    help="Objaverse: keep objects annotated with at least this many faces.")
    max_faces: int | None = setting(None, min=0, flag="max-face-count", help="Objaverse: ... at most this many faces.")
    min_vertices: int | None = setting(None, min=0, flag="min-vertex-count",
                                       help="Objaverse: ... at least this many vertices.")
    max_vertices: int | None = setting(None, min=0, flag="max-vertex-count",
                                       help="Objaverse: ... at most this many vertices.")
    min_likes: int | None = setting(None, min=0, help="Objaverse: keep objects with at least this many likes.")
    min_views: int | None = setting(None, min=0, help="Objaverse: ... at least this many views.")
    staff_picks: bool = setting(False, help="Objaverse: keep only Sketchfab staff picks.")
    lvis: tuple[str, ...] | None = setting(None, option=False)  # () any LVIS category; names: those (from --lvis)
    quality: str | None = setting(None, option=False)  # CSV or parquet file: uid + score (from --quality)
    min_quality: float | None = setting(None, help="Keep objects whose --quality score is at least this.")
    limit: int | None = setting(None, min=1, help="Then keep this many, drawn with --seed from what the other rules "
                                                  "kept (the paper: 200K, or 18K).")
    seed: int = setting(0, option=False)  # build-objaverse's --seed

    def active(self) -> bool:
        return any(v not in (None, False) for k, v in asdict(self).items() if k != "seed")

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}



@dataclass(frozen=True)
class FrontCrops:
    """How build-3dfront cuts rooms into crops."""

    crop: contract.FrontCrop = setting(
        "furniture", help="furniture: a cube around each furniture item; random: --crops-per-room random cubes; "
                          "room: the whole room.")
    crop_size: float = setting(1.0, min=0, min_open=True, help="Side of a crop cube in metres (mapped onto the 1 m workspace).")
    crops_per_room: int = setting(4, min=1, help="Random crops per room.")
    arch: str = setting("floor,wall", help="Architecture kinds to keep: any of floor, wall, ceiling, other (or 'none').")

    def __post_init__(self):
        check_ranges(self)

    def kinds(self) -> tuple[str, ...]:
        return () if self.arch == "none" else tuple(a.strip() for a in self.arch.split(",") if a.strip())


@dataclass(frozen=True)
class EvalParams:
    """What decides an evaluation's episodes and how they are judged, besides the actor (RLBench's
    protocol: 25 episodes a task, at most 25 keyframe actions each)."""

    episodes: int = setting(25, min=1, help="Episodes per task (seeds of --split).")
    split: contract.EvalSplit = setting(
        "test", help="Whose episodes: val for every choice (recipe, steps, checkpoint), test for the final table of "
                     "a finished one.")
    seed: int = setting(0, help="With the split, seeds every episode.")
    max_steps: int = setting(25, min=1, help="Keyframe actions allowed per episode.")
    perturb: str | None = setting(None, help="A COLOSSEUM factor or all_mixed (see collect-demos).")
    oracle_size: int | None = setting(None, min=1, help="With --expert: pass the experts' actions through the "
                                      "policy's action representation at this view size (the success a perfect "
                                      "policy would reach).")
    instruction: contract.Instruction = setting(
        "own", help="swapped: tell each episode another variation's instruction (half its task's variations on) and "
                    "judge it by its own, to measure grounding: the drop from own is how far the words are followed.")
    time: Literal["own", "zero"] = setting(
        "own", help="zero: hold the policy's time input (the keyframe index RVT feeds with the proprioception) at 0 "
                    "though it was trained with it, to measure how much of its success it reads off the time step.")

    def __post_init__(self):
        check_ranges(self)
