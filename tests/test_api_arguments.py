"""`sphstudy.estimate`: an open axis in a box works, and every malformed argument is refused
with a message that names it (issue 33, findings 9 and 13)."""

import numpy as np
import pytest

import sphstudy
from tests.roundoff import gradient_floor

N_SIDE = 8
DX = 1.0 / N_SIDE
DX_OVER_H = 0.7


def _lattice(dim=3):
    axis = (np.arange(N_SIDE) + 0.5) * DX
    grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), -1).reshape(-1, dim)
    return grid


def test_an_open_axis_in_a_box_gives_the_periodic_gradients_where_supports_are_whole():
    # given a lattice periodic along x and z, open along y, and a wave along x
    positions = _lattice()
    k = 2 * np.pi
    values = np.sin(k * positions[:, 0])
    h = DX / DX_OVER_H
    # when estimated in the box with y open, and in the fully periodic box
    opened = sphstudy.estimate(positions, h, values, box=[1, 1, 1],
                               periodic=[True, False, True], gradients=["standard"])  # fmt: skip
    wrapped = sphstudy.estimate(positions, h, values, box=1.0, gradients=["standard"])
    # then particles whose support κh reaches no missing layer (the first lies at −Δx/2 and
    # 1 + Δx/2) have the periodic estimate (the same pairs, summed in another order: the
    # round-off bound), and those whose support does lose neighbours
    reach = 2.0 * h
    y = positions[:, 1]
    whole = (y - reach > -DX / 2) & (y + reach < 1 + DX / 2)
    assert whole.any() and not whole.all()
    scale = k  # A₀|k|
    floor = gradient_floor("cubic", DX_OVER_H, h / 1.0) * scale
    diff = np.abs(opened.gradients["standard"] - wrapped.gradients["standard"])
    assert diff[whole].max() <= floor
    assert np.all(opened.neighbours[~whole] < wrapped.neighbours[~whole])


VALID = {"h": DX / DX_OVER_H, "box": 1.0}


@pytest.mark.parametrize("change, named", [
    ({"positions": np.zeros((0, 3)), "values": np.zeros(0)}, "positions: no particles"),
    ({"gradients": "corrected"}, "gradients must be a sequence of names, got the string"),
    ({"laplacians": "brookshaw"}, "laplacians must be a sequence of names"),
    ({"box": [1.0, 1.0]}, "box must be one value or 3"),
    ({"periodic": [True, False]}, "periodic must be one value or 3"),
    ({"periodic": "yes"}, "periodic must be True/False per axis, got 'yes'"),
    ({"periodic": 1}, "periodic must be True/False per axis, got 1"),
    ({"box": "big"}, "box must be numbers, got 'big'"),
    ({"box": [1.0, float("nan"), 1.0]}, "box must hold finite positive sides"),
    ({"h": 1e-9}, "h: no particle has a neighbour within its support"),
])  # fmt: skip
def test_a_malformed_argument_is_refused_naming_it(change, named):
    # given a valid call with one argument made malformed
    positions = _lattice()
    args = {"positions": positions, "values": np.sin(positions[:, 0]), **VALID, **change}
    # when estimated, then the message names the argument and what it must be
    with pytest.raises(ValueError, match=named.replace("(", r"\(")):
        sphstudy.estimate(args.pop("positions"), args.pop("h"), args.pop("values"), **args)


def test_two_d_positions_with_a_three_sided_box_are_refused_naming_box():
    # given 2-d positions and a box of three sides
    positions = _lattice(dim=2)
    # when estimated, then the box is named against the positions' dimension
    with pytest.raises(ValueError, match="box must be one value or 2 .* got 3"):
        sphstudy.estimate(positions, DX / DX_OVER_H, positions[:, 0], box=[1, 1, 1])
