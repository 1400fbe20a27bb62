"""The values that travel together, as validated frozen records.

:class:`BinGeometry` fixes what an agent sees and how it acts: the visibility radius, the
inner ("hold") bin and the ring's sectors, hence the ``P = 1 + num_sectors`` bins and the
action centres. :class:`Gains` is the waypoint controller: PD gains, force limit and the
step it runs at. Environments, transforms, the VMAS bridge, the shield, checkpoints and
exported metadata take and store them whole.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields

import torch

from swarm_rl.core.geometry import action_centres, num_bins


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class BinGeometry:
    """Visibility radius ``d_lim``, inner-bin radius ``r_in`` in ``(0, d_lim)`` and the
    number of ring sectors (``P = 1 + num_sectors`` bins and actions)."""

    d_lim: float = 1.0
    r_in: float = 0.2
    num_sectors: int = 8

    def __post_init__(self):
        object.__setattr__(self, "d_lim", _positive("d_lim", self.d_lim))
        r_in = self.r_in
        if isinstance(r_in, bool) or not (isinstance(r_in, (int, float)) and 0 < r_in < self.d_lim):
            raise ValueError(f"r_in must lie in (0, d_lim) = (0, {self.d_lim}), got {r_in!r}")
        object.__setattr__(self, "r_in", float(r_in))
        if isinstance(self.num_sectors, bool) or not isinstance(self.num_sectors, int) or self.num_sectors < 1:
            raise ValueError(f"num_sectors must be an integer >= 1, got {self.num_sectors!r}")

    @property
    def num_bins(self) -> int:
        """``P``: the inner bin and one per sector."""
        return num_bins(self.num_sectors)

    def action_centres(self, device: torch.device | str = "cpu") -> torch.Tensor:
        """[P, 2] the waypoint offsets of the actions (bin 0: the origin, "hold")."""
        return action_centres(r_in=self.r_in, d_lim=self.d_lim, num_sectors=self.num_sectors, device=device)

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_mapping(cls, values: Mapping, *, source: str = "geometry") -> BinGeometry:
        """The record of a mapping's ``d_lim``, ``r_in``, ``num_sectors`` (other keys are
        ignored, missing ones take the defaults); a ValueError names ``source``."""
        return _from_mapping(cls, values, source)


@dataclass(frozen=True)
class Gains:
    """The waypoint PD controller ``u = clip(kp c - kd v, u_max)`` and its step ``dt``."""

    kp: float = 4.0
    kd: float = 3.0
    u_max: float = 3.0
    dt: float = 0.1

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, _positive(f.name, getattr(self, f.name)))

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_mapping(cls, values: Mapping, *, source: str = "gains") -> Gains:
        """As :meth:`BinGeometry.from_mapping`, for ``kp``, ``kd``, ``u_max``, ``dt``."""
        return _from_mapping(cls, values, source)


def _from_mapping(cls, values: Mapping, source: str):
    if not isinstance(values, Mapping):
        raise ValueError(f"{source}: expected a mapping of {', '.join(f.name for f in fields(cls))}, "
                         f"got {type(values).__name__}")
    try:
        return cls(**{f.name: values[f.name] for f in fields(cls) if f.name in values})
    except ValueError as error:
        raise ValueError(f"{source}: {error}") from None
