"""Shared sim fixtures: the arm kinematics and a cell with the peg test fixture (see sim_helpers)."""
from __future__ import annotations

from typing import Iterator

from facet0_sim.headless import use_headless_gl

use_headless_gl()  # mujoco picks its GL backend on import

import pytest  # noqa: E402
from sim_helpers import PegFixture  # noqa: E402

from facet0_sim.cell import Cell, CellConfig  # noqa: E402
from facet0_sim.robot import ArmKinematics  # noqa: E402


@pytest.fixture(scope="session")
def kinematics() -> ArmKinematics:
    return ArmKinematics.from_mjcf()


@pytest.fixture
def peg_cell() -> Cell:
    cell = Cell(CellConfig(), PegFixture())
    yield cell
    cell.close()


@pytest.fixture(scope="module")
def cell() -> Iterator[Cell]:
    """One bare cell per test module (building one takes a while)."""
    cell = Cell(CellConfig())
    yield cell
    cell.close()


@pytest.fixture
def fresh_cell(cell: Cell) -> Cell:
    """That cell reset with seed 0: home posture, zero torque, gripper open, time 0."""
    cell.reset(seed=0)
    return cell
