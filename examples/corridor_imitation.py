"""How good can a table policy on the corridor's discretised state be? (docs/results-navigation-corridor.md)

A scripted controller that knows the true pose drives to the point below the target room's door
and then north into the room (waypoints; no learning). Its (discretised state, action) pairs over
``--episodes`` episodes give (1) the aliasing of the path: the share of its steps taken in states
where it also used another action; (2) a table policy, the majority action per state (unseen
states: forward), evaluated greedily like the learners in examples/corridor.py. If (2) reaches the
room, the discretiser can represent a solution and the learners' failure is one of finding it.

Run: ``OMP_NUM_THREADS=1 python examples/corridor_imitation.py [--room 3] [--noise 1] [--bearings 8]``.
"""

import argparse
import math
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(__file__))
from corridor import SENSOR_ANGLES, corridor_params, greedy_eval  # noqa: E402

from qirl_envs import Corridor, RangeDiscretizer, office_floor_plan  # noqa: E402
from qirl_torch.cli.common import positive_int  # noqa: E402


def scripted_actions(pose: torch.Tensor, door_x: float, corridor_y: float, room_y: float) -> torch.Tensor:
    """Waypoint controller on the true pose ``[B, 3]`` -> action int64 ``[B]`` (0 forward, 1/2
    forward-left/right, 3/4 turn left/right): to ``(door_x, corridor_y)``, then to ``(door_x, room_y)``."""
    x, y, th = pose.unbind(-1)
    below = (x - door_x).abs() < 0.15
    tx = torch.full_like(x, door_x)
    ty = torch.where(below | (y > corridor_y + 0.3), torch.full_like(y, room_y), torch.full_like(y, corridor_y))
    # far from the door: aim along the corridor at a point 1 m ahead on the centre line
    far = ~below & (y <= corridor_y + 0.3)
    tx = torch.where(far, torch.minimum(x + 1.0, torch.full_like(x, door_x)), tx)
    err = torch.remainder(torch.atan2(ty - y, tx - x) - th + math.pi, 2 * math.pi) - math.pi
    a = torch.where(err.abs() < 0.15, 0, torch.where(err.abs() < 0.6, torch.where(err > 0, 1, 2), torch.where(err > 0, 3, 4)))
    return a.to(torch.int64)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--room", type=int, default=3, help="target room on the north side, 0-4 (default 3, the paper's)")
    parser.add_argument("--noise", type=float, default=1.0, help="sensor-noise factor (default 1)")
    parser.add_argument("--bearings", type=positive_int, default=8, help="goal-bearing sectors of the discretiser (default 8)")
    parser.add_argument("--episodes", type=positive_int, default=2000, help="episodes of the scripted controller (default 2000)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    plan = office_floor_plan(target_room=("north", args.room))
    params = corridor_params(args.noise, 400)
    disc = RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=args.bearings, sensor_angles=SENSOR_ANGLES)
    S, A = disc.num_states, 5
    core = Corridor(plan, params)
    x0, y0, x1, y1 = plan.rooms[plan.target].tolist()
    door_x, corridor_y, room_y = (x0 + x1) / 2, plan.start[1], (y0 + y1) / 2
    g = torch.Generator().manual_seed(0)
    n = args.episodes
    state, obs = core.reset(n, g)
    alive = torch.ones(n, dtype=torch.bool)
    counts = torch.zeros(S, A, dtype=torch.int64)
    reached = torch.zeros(n, dtype=torch.bool)
    for t in range(params.max_steps):
        a = scripted_actions(state.pose, door_x, corridor_y, room_y)
        s = disc(obs)
        counts.index_put_((s[alive], a[alive]), torch.ones(int(alive.sum()), dtype=torch.int64), accumulate=True)
        state, obs, reward, term, trunc = core.step(state, a, g)
        reached |= alive & term & (reward > 0)
        alive &= ~(term | trunc)
        if not bool(alive.any()):
            break
    steps = counts.sum()
    conflicted = (counts > 0).sum(1) > 1  # [S]: states where the controller used several actions
    share = float(counts[conflicted].sum() / steps)
    majority = counts.argmax(1)  # unseen states: argmax of zeros = 0 (forward)
    ev = greedy_eval(majority[None, :], 1000, 77, plan, params, disc)
    print(f"room north {args.room}, noise x{args.noise:g}, {S} states: scripted controller (true pose) reached the room "
          f"in {float(reached.float().mean()):.3f} of {n} episodes; {int((counts.sum(1) > 0).sum())} states visited, "
          f"{int(conflicted.sum())} of them with more than one action, holding {share:.3f} of its {int(steps)} steps")
    print(f"  majority-action table policy (discretised state only), 1000 greedy episodes: success "
          f"{float(ev['success'][0]):.3f}, collisions {float(ev['collision'][0]):.3f}, timeouts {float(ev['timeout'][0]):.3f}")


if __name__ == "__main__":
    main()
