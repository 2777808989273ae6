"""Training recipes: every setting that decides what a trained model is, in one config dataclass.

``train --recipe NAME`` starts from a named recipe and overrides its fields by name
(``--steps 600``, ``--no-mask-table``); the whole recipe is written into ``run.json``. ``mira`` is
the method of the paper with what this project measured makes it work (docs/design_notes.md,
"Network inputs" and "What the training recipe rests on"); the paper's two ablations are the same
recipe with one change each.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field

import numpy as np

from mira_policy.agent import AgentConfig
from mira_policy.augment import ROTATION_FILLS
from mira_policy.dataset import DemoDataset, EpisodeSource
from mira_policy.inputs import InputConfig
from mira_policy.training import TrainConfig

PROJECTIONS = ("orthographic", "perspective")
# Pixels where the render hit no surface read this RGB with ``grey_background``: mid-grey, zero
# once centred (short fits leave the NeRF's background at 0.4-0.6, long ones learn it dark).
NO_SURFACE_GREY = 0.5
_DEFAULT_TRANSPORT_FCN = AgentConfig().transport.fcn


def _help(text: str, **extra: object) -> dict:
    return {"help": text, **extra}


@dataclass(frozen=True)
class Recipe:
    # optimisation
    steps: int = field(default=2000, metadata=_help("optimiser steps of each network"))
    learning_rate: float = field(default=1e-3, metadata=_help("Adam's rate at step 0"))
    final_learning_rate: float = field(
        default=3e-5, metadata=_help("the rate decays linearly to this at the last step")
    )
    pick_ensemble: int = field(
        default=2,
        metadata=_help(
            "networks trained apart (seeds seed, seed+1, ...) whose pick values are averaged; the first one's "
            "Transport is kept"
        ),
    )
    # equation 5: negatives
    multiview_negatives: bool = field(
        default=True, metadata=_help("the softmax runs over negative views too (off: the paper's ablation)")
    )
    negatives: int = field(default=4, metadata=_help("negative views batched with each pick example"))
    place_negatives: int = field(default=12, metadata=_help("negative views batched with each place example"))
    hard_negatives: int = field(default=2, metadata=_help("of the pick negatives, this many from mined hard views"))
    place_hard_negatives: int = field(default=8, metadata=_help("of the place negatives, this many mined"))
    hard_mining_every: int = field(default=100, metadata=_help("steps between hard-view mining passes"))
    near_positive_deg: float = field(
        default=10.0, metadata=_help("views within this angle of the demonstrated one are never negatives")
    )
    fine_place_negatives: bool = field(
        default=False,
        metadata=_help("negatives in the full-resolution place loss too (off: the coarse one only, 2x faster)"),
    )
    fine_place_rotations: int = field(
        default=11, metadata=_help("rotations besides the demonstrated one in the full-resolution place softmax")
    )
    coarse_place_weight: float = field(default=1.0, metadata=_help("weight of the coarse place loss"))
    # examples
    pick_offset_px: float = field(
        default=12.0, metadata=_help("half the Transport examples ask from a pick up to this far off the label")
    )
    rotation_augmentation: bool = field(default=True, metadata=_help("all views turned by one random angle"))
    place_rotation_augmentation: bool = field(
        default=True, metadata=_help("place views also turned on their own by whole rotation bins")
    )
    rotation_fill: str = field(
        default="reflection", metadata=_help("what pixels turned in from outside a view read", choices=ROTATION_FILLS)
    )
    # inputs and networks
    projection: str = field(
        default="orthographic",
        metadata=_help(
            "the projection of the demonstrations' views (perspective: the paper's ablation)", choices=PROJECTIONS
        ),
    )
    table_relative_depth: bool = field(default=True, metadata=_help("depth measured from the table plane"))
    pick_relief: bool = field(default=True, metadata=_help("the pick network reads the depth's relief"))
    mask_table: bool = field(default=True, metadata=_help("every input zero on the table (needs table_relative_depth)"))
    grey_background: bool = field(default=True, metadata=_help("pixels that hit no surface read mid-grey"))
    coarse_networks: bool = field(
        default=True, metadata=_help("the Transport's coarse pass has query and key networks of its own")
    )
    transport_width: int = field(
        default=_DEFAULT_TRANSPORT_FCN.base_width, metadata=_help("Transport networks' full-resolution channels")
    )
    transport_levels: int = field(
        default=_DEFAULT_TRANSPORT_FCN.levels, metadata=_help("Transport networks' resolution levels")
    )

    def __post_init__(self) -> None:
        problems = [
            f"{name} must be >= {low}"
            for name, low in (
                ("steps", 1),
                ("pick_ensemble", 1),
                ("negatives", 0),
                ("place_negatives", 0),
                ("hard_negatives", 0),
                ("place_hard_negatives", 0),
                ("hard_mining_every", 1),
                ("fine_place_rotations", 0),
                ("transport_width", 1),
                ("transport_levels", 1),
            )
            if getattr(self, name) < low
        ]
        for name in (
            "learning_rate",
            "final_learning_rate",
            "coarse_place_weight",
            "near_positive_deg",
            "pick_offset_px",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                problems.append(f"{name} must be finite and >= 0")
        if self.mask_table and not self.table_relative_depth:
            problems.append("mask_table needs table_relative_depth (the table is found from it)")
        if self.rotation_fill not in ROTATION_FILLS:
            problems.append(f"rotation_fill must be one of {ROTATION_FILLS}")
        if self.projection not in PROJECTIONS:
            problems.append(f"projection must be one of {PROJECTIONS}")
        if problems:
            raise ValueError("; ".join(problems))

    def agent_config(self) -> AgentConfig:
        """The networks and inputs this recipe trains."""
        config = AgentConfig()
        inputs = dataclasses.replace(
            config.inputs,
            table_relative=self.table_relative_depth,
            pick_relief=self.pick_relief,
            mask_table=self.mask_table,
            no_surface_rgb=NO_SURFACE_GREY if self.grey_background else None,
        )
        fcn = dataclasses.replace(config.transport.fcn, base_width=self.transport_width, levels=self.transport_levels)
        transport = dataclasses.replace(config.transport, fcn=fcn, coarse_networks=self.coarse_networks)
        return with_input_channels(dataclasses.replace(config, transport=transport), inputs)

    @property
    def mines_hard_views(self) -> bool:
        return self.multiview_negatives and (self.hard_negatives > 0 or self.place_hard_negatives > 0)

    def dataset(self, source: EpisodeSource, config: AgentConfig) -> DemoDataset:
        return DemoDataset(
            source,
            n_negatives=self.negatives,
            input_config=config.inputs,
            rotation_augmentation=self.rotation_augmentation,
            n_hard_negatives=self.hard_negatives,
            near_positive_rad=float(np.radians(self.near_positive_deg)),
            pick_offset_px=self.pick_offset_px,
            n_rotations=config.transport.n_rotations,
            n_place_negatives=self.place_negatives,
            n_place_hard_negatives=self.place_hard_negatives,
            place_rotation_augmentation=self.place_rotation_augmentation,
            rotation_fill=self.rotation_fill,
        )

    def train_config(self, seed: int, **run: object) -> TrainConfig:
        """The training loop's settings: this recipe's, with the run's own (checkpointing, device,
        starting weights) passed through by ``TrainConfig`` field name."""
        return TrainConfig(
            steps=self.steps,
            learning_rate=self.learning_rate,
            final_learning_rate=self.final_learning_rate,
            seed=seed,
            multiview_negatives=self.multiview_negatives,
            coarse_place_weight=self.coarse_place_weight,
            fine_place_negatives=self.fine_place_negatives,
            fine_place_rotations=self.fine_place_rotations,
            hard_mining_every=self.hard_mining_every if self.mines_hard_views else 0,
            **run,
        )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Recipe:
        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown recipe fields {unknown}")
        return cls(**d)


def with_input_channels(config: AgentConfig, inputs: InputConfig) -> AgentConfig:
    """``config`` with ``inputs``, each network reading its channels of them (all of them, unnamed,
    where there is no relief channel: the configuration of the checkpoints from before it)."""
    relief = inputs.relief_channel
    pick_fcn = dataclasses.replace(config.pick.fcn, input_channels=inputs.pick_channels if relief else None)
    transport_fcn = dataclasses.replace(
        config.transport.fcn, input_channels=inputs.transport_channels if relief else None
    )
    return dataclasses.replace(
        config,
        inputs=inputs,
        pick=dataclasses.replace(config.pick, fcn=pick_fcn),
        transport=dataclasses.replace(config.transport, fcn=transport_fcn),
    )


MIRA = Recipe()
RECIPES: dict[str, Recipe] = {
    "mira": MIRA,
    # equation 5's softmax over the positive view alone: no negatives to batch or mine
    "no-multiview-negatives": dataclasses.replace(
        MIRA, multiview_negatives=False, negatives=0, place_negatives=0, hard_negatives=0, place_hard_negatives=0
    ),
    # pinhole views at the grid's poses (demonstrations collected with --projection perspective)
    "perspective": dataclasses.replace(MIRA, projection="perspective"),
}


def recipe_field_types() -> dict[str, type]:
    """Each field's Python type, for building a command line from the dataclass."""
    hints = typing.get_type_hints(Recipe)
    return {f.name: hints[f.name] for f in dataclasses.fields(Recipe)}
