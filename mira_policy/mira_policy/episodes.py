"""Demonstration episodes on disk: one directory per episode, written atomically, read as an EpisodeSource.

An episode is either collected in the sim cell from a seeded scene and the oracle's poses
(``<root>/seed_000042/``, ``episode_name(seed)``) or taught by a person on any cell
(``<root>/taught_20270105-101502-3f2a/``, ``taught_episode_name()``): a taught one has no seed,
distribution or oracle, and says who taught it, when and how (``taught``). Layout::

    episode.json        format_version, task, distribution, seed, the oracle tip poses (or ``taught``),
                        the labels, one entry per rendered view and free-form ``info`` (fit
                        statistics, timings; block-insertion's ``slot_clearance_mm``; absent: 3 mm)
    capture/            the capture set the NeRF was fitted to (``CaptureSet.save``), so the views
                        can be rendered again with a better NeRF
    views/view_000.png  rendered RGB (8 bit), one per view
    views/view_000.npy  rendered depth, float32 metres along the view's rays (NaN: no surface)

``episode.json`` fields: ``views`` is a list of ``{role, rgb, depth, T_base_view (4x4 row-major),
width, height, pixel_size_m, near_m, far_m, roll_rad, pitch_rad}`` (perspective views, the
ablation, add ``projection: perspective`` and ``focal_px``; depth is then camera z) with role ``pick`` (the view
aligned with the pick tip), ``place`` (aligned with the place tip for that pick) or ``negative`` (a view
of the test-time grid);
``labels.pick`` / ``labels.place`` are ``{view_index, u, v, depth_m, angle_rad}`` with continuous
pixel coordinates (column u, row v; the integer label is the nearest pixel); ``labels`` also keeps
``theta_pick_rad`` and the tip poses the labels were made from (``T_base_tip_pick``,
``T_base_tip_place``, see ``mira_policy.labels``); ``oracle`` keeps the oracle's own poses, ``taught``
the taught ones with ``by``, ``at`` (UTC, ISO 8601) and ``method`` (clicked on rendered views,
freedrive: the arm moved there by hand, or one of each).
Version 1 (every episode seeded, from the oracle) still loads.

An episode is assembled in a hidden temporary directory next to it and renamed into place as the
last step, so a visible episode directory is always complete; collection skips those (resume).
"""

from __future__ import annotations

import datetime
import json
import os
import re
import secrets
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from mira_common.capture_set import CaptureSet
from mira_common.views import OrthographicView, PerspectiveView, View
from mira_policy.agent import rotation_bin
from mira_policy.dataset import Demonstration, PixelLabel
from mira_policy.seeds import seed_split, split_seed
from mira_policy.surface_depth import reference_depth_m

FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
TAUGHT_METHODS = ("clicked", "freedrive", "clicked and freedrive")  # how the two poses were shown
EPISODE_FILE = "episode.json"
SKIPPED_FILE = "skipped.jsonl"  # training seeds that gave no episode, with the reason; not tried again
ROLES = ("pick", "place", "negative")
EPISODE_NAME = re.compile(r"seed_\d{6,}|taught_\d{8}-\d{6}-[0-9a-f]{4}")


def episode_name(seed: int) -> str:
    return f"seed_{seed:06d}"


def taught_episode_name(at: datetime.datetime | None = None) -> str:
    """A new taught episode's directory name: its UTC time and a random suffix (two in a second differ)."""
    at = at or datetime.datetime.now(datetime.UTC)
    return f"taught_{at.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(2)}"


def is_episode_name(name: str) -> bool:
    return EPISODE_NAME.fullmatch(name) is not None


@dataclass(frozen=True)
class ViewLabel:
    view_index: int
    u: float
    v: float
    depth_m: float
    angle_rad: float = 0.0

    def pixel(self) -> tuple[int, int]:
        return round(float(self.u)), round(float(self.v))


@dataclass
class StoredEpisode:
    task: str
    distribution: str | None  # None: taught (a real cell's scenes have no distribution)
    seed: int | None  # None: taught
    views: Sequence[View]
    roles: Sequence[str]
    rgb: np.ndarray  # (V, H, W, 3) uint8
    depth_m: np.ndarray  # (V, H, W) float32
    pick: ViewLabel
    place: ViewLabel
    oracle: dict | None  # T_base_tip_pick, T_base_tip_place (4x4 lists), object_name; None: taught
    labels_extra: dict = field(default_factory=dict)  # theta_pick_rad, T_base_tip_pick, T_base_tip_place
    info: dict = field(default_factory=dict)
    capture: CaptureSet | None = None
    taught: dict | None = None  # by, at, method, T_base_tip_pick, T_base_tip_place

    def __post_init__(self) -> None:
        if (self.oracle is None) == (self.taught is None):
            raise ValueError("an episode comes from the oracle or is taught: exactly one of oracle and taught")
        if self.oracle is not None and self.seed is None:
            raise ValueError("an oracle episode has the seed of its scene")
        if self.taught is not None and self.taught.get("method") not in TAUGHT_METHODS:
            raise ValueError(f"taught.method must be one of {TAUGHT_METHODS}, got {self.taught.get('method')!r}")
        n = len(self.views)
        if self.rgb.shape[:1] != (n,) or self.depth_m.shape != self.rgb.shape[:3] or len(self.roles) != n:
            raise ValueError("views, roles, rgb and depth disagree in number or size")
        if any(role not in ROLES for role in self.roles):
            raise ValueError(f"roles must be among {ROLES}")
        for label in (self.pick, self.place):
            u, v = label.pixel()
            if not (0 <= label.view_index < n and 0 <= u < self.rgb.shape[2] and 0 <= v < self.rgb.shape[1]):
                raise ValueError(f"label {label} outside the views")

    def demonstration(self, n_rotations: int) -> Demonstration:
        pu, pv = self.pick.pixel()
        qu, qv = self.place.pixel()
        return Demonstration(
            rgb=self.rgb.astype(np.float32) / 255.0,
            depth_m=self.depth_m.astype(np.float32),
            views=list(self.views),
            pick=PixelLabel(self.pick.view_index, pu, pv),
            place=PixelLabel(self.place.view_index, qu, qv, rotation_bin(self.place.angle_rad, n_rotations)),
        )


def surface_offset_m(depth_m: np.ndarray, label: ViewLabel, kind: str) -> float:
    """Reference depth near the label pixel (``mira_policy.surface_depth``) minus the tip's depth;
    NaN when no surface is rendered there. For a pick it is the render's depth error; for a place,
    how far the goal's rim lies behind the released tip (negative when the tip goes below the rim)."""
    u, v = label.pixel()
    return reference_depth_m(depth_m[label.view_index], u, v, kind) - label.depth_m


def _view_entry(view: View, role: str, index: int) -> dict:
    extra = {"projection": "perspective", "focal_px": view.focal_px} if view.projection == "perspective" else {}
    return extra | {
        "role": role,
        "rgb": f"views/view_{index:03d}.png",
        "depth": f"views/view_{index:03d}.npy",
        "T_base_view": np.asarray(view.T_base_view).tolist(),
        "width": view.width,
        "height": view.height,
        "pixel_size_m": view.pixel_size_m,
        "near_m": view.near_m,
        "far_m": view.far_m,
        "roll_rad": view.roll_rad,
        "pitch_rad": view.pitch_rad,
    }


def _label_entry(label: ViewLabel) -> dict:
    return {k: float(getattr(label, k)) for k in ("u", "v", "depth_m", "angle_rad")} | {"view_index": label.view_index}


def write_episode(root: Path | str, episode: StoredEpisode, name: str | None = None) -> Path:
    """Write ``episode`` atomically as ``root/name``, by default ``episode_name(seed)`` (a taught
    one: a new ``taught_episode_name()``); FileExistsError if it is already there."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    if name is None:
        name = episode_name(episode.seed) if episode.taught is None else taught_episode_name()
    if not is_episode_name(name):
        raise ValueError(f"{name!r} is not an episode name")
    final = root / name
    if final.exists():
        raise FileExistsError(f"{final} exists")
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=root))
    try:
        if episode.capture is not None:
            episode.capture.save(tmp / "capture")
        (tmp / "views").mkdir()
        entries = []
        for i, (view, role) in enumerate(zip(episode.views, episode.roles)):
            entry = _view_entry(view, role, i)
            cv2.imwrite(str(tmp / entry["rgb"]), cv2.cvtColor(episode.rgb[i], cv2.COLOR_RGB2BGR))
            np.save(tmp / entry["depth"], episode.depth_m[i].astype(np.float32))
            entries.append(entry)
        meta = {
            "format_version": FORMAT_VERSION,
            "task": episode.task,
            "distribution": episode.distribution,
            "seed": episode.seed,
            "oracle": episode.oracle,
            "taught": episode.taught,
            "labels": {"pick": _label_entry(episode.pick), "place": _label_entry(episode.place)} | episode.labels_extra,
            "views": entries,
            "info": episode.info,
        }
        with open(tmp / EPISODE_FILE, "w") as f:
            json.dump(meta, f, indent=1, allow_nan=True)
            f.flush()
            os.fsync(f.fileno())
        os.rename(tmp, final)  # the episode appears whole or not at all
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def is_complete(root: Path | str, seed: int) -> bool:
    return (Path(root) / episode_name(seed) / EPISODE_FILE).is_file()


def remove_stale_temporaries(root: Path | str) -> list[Path]:
    """Delete what an interrupted collector left behind (hidden ``.seed_*.tmp-*`` directories; a
    taught episode's may be one the teach node is writing now)."""
    root = Path(root)
    stale = sorted(root.glob(".seed_*.tmp-*")) if root.is_dir() else []
    for path in stale:
        shutil.rmtree(path, ignore_errors=True)
    return stale


def load_episode(directory: Path | str, with_capture: bool = False) -> StoredEpisode:
    directory = Path(directory)
    meta = json.loads((directory / EPISODE_FILE).read_text())
    if meta.get("format_version") not in READABLE_VERSIONS:
        raise ValueError(f"{directory}: unsupported episode format {meta.get('format_version')}")
    views, roles, rgb, depth = [], [], [], []
    for entry in meta["views"]:
        common = {
            "T_base_view": np.array(entry["T_base_view"], dtype=float),
            "width": int(entry["width"]),
            "height": int(entry["height"]),
            "pixel_size_m": float(entry["pixel_size_m"]),
            "near_m": float(entry["near_m"]),
            "far_m": float(entry["far_m"]),
            "roll_rad": float(entry["roll_rad"]),
            "pitch_rad": float(entry["pitch_rad"]),
        }
        if entry.get("projection", "orthographic") == "perspective":
            views.append(PerspectiveView(focal_px=float(entry["focal_px"]), **common))
        else:
            views.append(OrthographicView(**common))
        roles.append(entry["role"])
        bgr = cv2.imread(str(directory / entry["rgb"]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"{directory}: cannot read {entry['rgb']}")
        rgb.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        depth.append(np.load(directory / entry["depth"]).astype(np.float32))
    labels = dict(meta["labels"])

    def label(d: dict) -> ViewLabel:
        return ViewLabel(int(d["view_index"]), float(d["u"]), float(d["v"]), float(d["depth_m"]), float(d["angle_rad"]))

    pick, place = label(labels.pop("pick")), label(labels.pop("place"))
    capture_dir = directory / "capture"
    return StoredEpisode(
        task=meta["task"],
        distribution=meta.get("distribution"),
        seed=None if meta.get("seed") is None else int(meta["seed"]),
        views=views,
        roles=roles,
        rgb=np.stack(rgb),
        depth_m=np.stack(depth),
        pick=pick,
        place=place,
        oracle=meta.get("oracle"),
        taught=meta.get("taught"),
        labels_extra=labels,
        info=meta.get("info", {}),
        capture=CaptureSet.load(capture_dir) if with_capture and capture_dir.is_dir() else None,
    )


def complete_episode_dirs(root: Path | str) -> list[Path]:
    """The directories of the complete episodes under ``root``: the seeded ones in seed order (names
    are zero-padded), then the taught ones in the order they were taught."""
    return sorted(p.parent for p in Path(root).glob(f"*/{EPISODE_FILE}") if is_episode_name(p.parent.name))


class EpisodeDirectory:
    """``EpisodeSource`` over the complete episodes under ``root`` (sorted by seed; the first ``limit``)."""

    def __init__(
        self,
        root: Path | str,
        n_rotations: int,
        limit: int | None = None,
        task: str | None = None,
        distribution: str | None = None,
    ):
        self.root = Path(root)
        self.n_rotations = n_rotations
        paths = complete_episode_dirs(self.root)
        if task is not None or distribution is not None:
            keep = []
            for p in paths:
                meta = json.loads((p / EPISODE_FILE).read_text())
                if (task is None or meta["task"] == task) and (
                    distribution is None or meta.get("distribution") == distribution
                ):
                    keep.append(p)
            paths = keep
        self.paths = paths[:limit] if limit is not None else paths

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index: int) -> Demonstration:
        return load_episode(self.paths[index]).demonstration(self.n_rotations)

    def seeds(self) -> list[int]:
        """Seeds of the seeded episodes (taught ones have none)."""
        return [int(p.name.split("_")[1]) for p in self.paths if p.name.startswith("seed_")]

    def names(self) -> list[str]:
        return [p.name for p in self.paths]


def record_skipped(root: Path | str, seed: int, reason: str) -> None:
    with open(Path(root) / SKIPPED_FILE, "a") as f:
        f.write(json.dumps({"seed": seed, "reason": reason}) + "\n")


def skipped_seeds(root: Path | str) -> set[int]:
    path = Path(root) / SKIPPED_FILE
    if not path.is_file():
        return set()
    return {int(json.loads(line)["seed"]) for line in path.read_text().splitlines() if line.strip()}


def complete_seeds(root: Path | str) -> list[int]:
    """Seeds of the complete seeded episodes under ``root``."""
    return sorted(int(p.name.split("_")[1]) for p in complete_episode_dirs(root) if p.name.startswith("seed_"))


def seeds_of_other_splits(root: Path | str, split: str) -> list[int]:
    """Seeds of the complete episodes in ``root`` that do not belong to ``split``."""
    return [s for s in complete_seeds(root) if seed_split(s) != split]


def seeds_to_collect(root: Path | str, wanted: int, split: str = "train") -> Iterator[int]:
    """Seeds of ``split`` in order that still need collecting, until ``wanted`` episodes are complete.

    Complete episodes and skipped seeds are passed over, so a rerun resumes where the last one stopped.
    The count is re-read before each seed: the caller writes (or skips) the yielded seed meanwhile.
    A directory holding another split's episodes is refused (ValueError, raised by this call, before
    any seed is drawn): training and validation never mix.
    """
    other = seeds_of_other_splits(root, split)
    if other:
        raise ValueError(f"{root} holds episodes of seeds {other}, which are not {split} seeds")

    def seeds() -> Iterator[int]:
        index = 0
        while len(complete_episode_dirs(root)) < wanted:  # taught episodes count too
            seed = split_seed(split, index)
            index += 1
            if is_complete(root, seed) or seed in skipped_seeds(root):
                continue
            yield seed

    return seeds()
