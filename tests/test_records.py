"""BinGeometry and Gains: validated, frozen, passed whole."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from swarm_rl.core.geometry import action_centres
from swarm_rl.core.records import BinGeometry, Gains
from swarm_rl.tasks import make_env
from swarm_rl.transforms import NeighbourGraph, WaypointController


@pytest.mark.parametrize("kwargs, field", [
    ({"d_lim": 0.0}, "d_lim"), ({"d_lim": float("inf")}, "d_lim"), ({"r_in": 1.0}, "r_in"),
    ({"r_in": -0.1}, "r_in"), ({"num_sectors": 0}, "num_sectors"), ({"num_sectors": 2.0}, "num_sectors"),
    ({"num_sectors": True}, "num_sectors"),
])
def test_a_bad_geometry_names_its_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        BinGeometry(**kwargs)


@pytest.mark.parametrize("field", ["kp", "kd", "u_max", "dt"])
def test_bad_gains_name_their_field(field):
    with pytest.raises(ValueError, match=field):
        Gains(**{field: -1.0})


def test_records_are_frozen_and_compare_by_value():
    geometry = BinGeometry(d_lim=2, r_in=0.5, num_sectors=6)
    with pytest.raises(dataclasses.FrozenInstanceError):
        geometry.d_lim = 3.0
    assert geometry == BinGeometry(d_lim=2.0, r_in=0.5, num_sectors=6) and isinstance(geometry.d_lim, float)
    assert geometry.num_bins == 7
    assert torch.equal(geometry.action_centres(), action_centres(r_in=0.5, d_lim=2.0, num_sectors=6))


def test_from_mapping_reads_its_fields_ignores_others_and_names_the_source():
    assert BinGeometry.from_mapping({"d_lim": 2.0, "r_in": 0.3, "eps": 0.7}) == BinGeometry(d_lim=2.0, r_in=0.3)
    assert Gains.from_mapping({}) == Gains()
    with pytest.raises(ValueError, match="^run.pt env_params: r_in must lie"):
        BinGeometry.from_mapping({"r_in": 5.0}, source="run.pt env_params")
    with pytest.raises(ValueError, match="expected a mapping"):
        Gains.from_mapping([1, 2])


def test_the_env_keeps_its_geometry_and_gains_as_records():
    env = make_env("rendezvous", num_agents=3, batch_size=[2], seed=0, d_lim=1.5, r_in=0.4, num_sectors=6, kp=5.0)
    assert env.geometry == BinGeometry(d_lim=1.5, r_in=0.4, num_sectors=6)
    assert env.gains == Gains(kp=5.0)
    assert (env.d_lim, env.num_bins, env.kp, env.dt) == (1.5, 7, 5.0, 0.1)
    with pytest.raises(AttributeError):
        env.d_lim = 2.0  # one source of truth: the record


def test_transforms_take_the_records_whole():
    geometry, gains = BinGeometry(num_sectors=4), Gains(kp=2.0, u_max=1.0)
    assert NeighbourGraph(geometry=geometry).num_bins == 5
    control = WaypointController(geometry=geometry, gains=gains)
    assert control.centres.shape == (5, 2) and (control.kp, control.u_max) == (2.0, 1.0)
    with pytest.raises(ValueError, match="geometry must be a BinGeometry"):
        NeighbourGraph(geometry={"d_lim": 1.0})
