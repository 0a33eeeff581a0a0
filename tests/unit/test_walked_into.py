"""Who moved into whom at a contact (services/sim/world_collision.walked_into): a person who
walks into a robot is told apart from a robot that drives or turns into a person."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from common.paths import ROOT
from services.sim.actors import Person
from services.sim.world import load_world
from services.sim.world_collision import CollisionChecker, Contacts, Footprint, Hit, walked_into

FP = Footprint()


def world_with(person: Person):
    base = load_world(ROOT / "worlds" / "small_room.yaml")
    return dataclasses.replace(base, solids=(), actors=(person,))


def walker(start: tuple[float, float], end: tuple[float, float], speed: float) -> Person:
    return Person("walker", np.array([start, end], dtype=float), speed)


def first_contact(world, pose_at, twist, t_end: float = 10.0) -> tuple[float, bool]:
    """(time, walked_into) at the first touch, stepping the clock by 20 ms."""
    checker = CollisionChecker(world, FP)
    for t in np.arange(0.0, t_end, 0.02):
        pose = pose_at(t)
        hits = checker.check(*pose, t)
        if hits:
            return t, all(walked_into(world, h, t, pose, twist, FP) for h in hits)
    raise AssertionError("no contact")


def test_a_person_walking_into_a_robot_standing_still():
    w = world_with(walker((0.3, 1.3), (3.0, 1.3), 0.8))  # from behind the robot
    _, by_actor = first_contact(w, lambda t: (1.6, 1.3, 0.0), (0.0, 0.0))
    assert by_actor


def test_a_person_overtaking_a_robot_that_drives_on():
    w = world_with(walker((0.2, 1.3), (3.0, 1.3), 0.8))
    _, by_actor = first_contact(w, lambda t: (1.0 + 0.35 * t, 1.3, 0.0), (0.35, 0.0))
    assert by_actor


def test_a_robot_driving_into_a_person_standing_still_is_the_robot():
    w = world_with(walker((2.5, 1.3), (2.5, 1.3001), 0.01))
    _, by_actor = first_contact(w, lambda t: (1.0 + 0.35 * t, 1.3, 0.0), (0.35, 0.0))
    assert not by_actor


@pytest.mark.parametrize("person_speed", [0.01, 0.8])
def test_a_robot_driving_head_on_into_a_walking_person_is_the_robot(person_speed):
    w = world_with(walker((3.0, 1.3), (0.0, 1.3), person_speed))
    _, by_actor = first_contact(w, lambda t: (0.8 + 0.35 * t, 1.3, 0.0), (0.35, 0.0))
    assert not by_actor


def test_a_robot_turning_its_corner_into_a_person_is_the_robot():
    # a person beside the front-left corner's circle; the robot turns left in place
    w = world_with(walker((1.45, 1.63), (1.45, 1.6301), 0.01))
    omega = 1.0
    _, by_actor = first_contact(
        w, lambda t: (1.6, 1.3, -math.pi / 2 + omega * t), (0.0, omega), t_end=4.0
    )
    assert not by_actor


def test_a_contact_going_on_is_reported_each_second_as_it_began():
    contacts = Contacts()
    wall, person = [Hit("w", "wall")], [Hit("walker", "actor")]
    asked = []

    def began(by: bool):
        return lambda: asked.append(by) or by

    assert contacts.update([], 0.0, began(True)) is None
    assert contacts.update(person, 0.0, began(True)) is True
    # the person is now inside the footprint and the robot drives on: still their contact
    assert contacts.update(person, 0.5, began(False)) is None
    assert contacts.update(person, 1.0, began(False)) is True
    assert asked == [True]
    assert contacts.update([], 1.1, began(False)) is None
    assert contacts.update(wall, 1.2, began(False)) is False  # a new contact, told anew
