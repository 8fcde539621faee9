"""Shared fixtures for the hedra_sim tests: models and IK solutions from the IK's own code."""

import math
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..'))

try:
    from hedra_ik.solver import IKSolver
except ImportError:  # the IK package is the single source of the robot model
    IKSolver = None
    # Without it only the linters can run; say so instead of failing at import.
    collect_ignore_glob = ['test_mjcf.py', 'test_settle.py', 'test_sim_*.py']
    print('hedra_sim tests: hedra_ik.solver is not importable, physics tests not collected')

# paper_sim goal set (total bend deg, bend direction deg, total twist deg, contraction):
# bends up to the workspace limit (90 deg; the model stays taut beyond it) in six
# directions, twists to the +-30 deg limit, contractions to the 0.3 limit, and mixes.
PAPER_SHAPES = (
    [(0.0, 0.0, 0.0, 0.0)]
    + [(bend, direction, 0.0, 0.0) for bend in (45.0, 90.0)
       for direction in (0.0, 60.0, 120.0, 180.0, 240.0, 300.0)]
    + [(0.0, 0.0, twist, 0.0) for twist in (-30.0, 30.0)]
    + [(0.0, 0.0, 0.0, c) for c in (0.15, 0.3)]
    + [(60.0, 30.0, 30.0, 0.2), (75.0, 210.0, -30.0, 0.1), (90.0, 330.0, 15.0, 0.3)]
)


def shape_goal(solver, shape):
    """Return the IK result for a shape given in degrees."""
    bend, direction, twist, contraction = shape
    return solver.solve_shape(math.radians(bend), math.radians(direction),
                              math.radians(twist), contraction)


@pytest.fixture(scope='session')
def paper_solver():
    """Return a paper_sim IK solver."""
    return IKSolver('paper_sim')


@pytest.fixture(scope='session')
def proto_solver():
    """Return a prototype IK solver."""
    return IKSolver('prototype')


@pytest.fixture(scope='session')
def paper_documents(paper_solver):
    """Return the hedra.solution/1 documents of the paper_sim goal set."""
    return [shape_goal(paper_solver, shape).to_document() for shape in PAPER_SHAPES]
