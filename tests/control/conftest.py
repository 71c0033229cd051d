"""Fixtures of the controller tests: one MuJoCo plant model per module, a fresh plant per test."""
from __future__ import annotations

import mujoco
import pytest
from control_plant import Plant, build_model


@pytest.fixture(scope="module")
def plant_model() -> mujoco.MjModel:
    return build_model()


@pytest.fixture
def plant(plant_model) -> Plant:
    return Plant(plant_model)
