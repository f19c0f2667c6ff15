"""A near-optimal centralised planner: the reference every results table measures against.

The planner knows every UAV's position at t0. It computes a connected formation that the cluster
reaches in (close to) the least time and flies it. Steps to connect of any method divided by the
planner's on the same episodes is the method's optimality gap.

**The problem.** A formation ``q`` is connected when some spanning tree of the UAVs has all its
edges no longer than the link range ``d``. For a fixed tree the least time ``T`` in which the
UAVs can reach such a formation is a second-order cone program (SOCP)::

    minimise T  such that  |q_i - p_i| <= v_max T   for every UAV i,
                           |q_i - q_j| <= d          for every edge (i, j) of the tree,
                           q_i in the state space S  (the cube).

Over all trees the problem is combinatorial; the planner solves it for a set of candidate trees
and keeps the best: the minimum spanning tree of the start, the star around each UAV, the tree
that :class:`~uav_cluster.controllers.FlyToNavigator` connects through, and then, from the best
formations, the minimum spanning tree of the formation itself until that stops improving (a
formation is feasible for its own minimum spanning tree, so each round is no worse). Every
candidate of an episode, and every episode of a batch, is one block of a single sparse conic
problem solved by Clarabel (the optional extra ``[planner]``), so the per-problem cost of the
solver's set-up is paid once per batch.

**Discrete moves.** In k of the six moves a UAV reaches the lattice points ``p + v_max dt z`` with
integer ``z``, ``|z|_1 <= k`` and ``|z|_1 = k`` modulo 2 (there is no hover: an early arrival
oscillates one move around its point). The planner solves the SOCP with the L1 ball, the link
range shortened to ``d - 2 v_max dt`` and the cube shrunk by ``v_max dt``, rounds each UAV's
offset to the nearest lattice point and then fixes its parity by moving the coordinate that
rounded worst to its other neighbour. Each UAV then ends within ``v_max dt`` (Euclidean) of its
planned point, so every tree edge is at most ``d`` long and every point is inside the cube.
**Guarantee:** with links up whenever in range (no dropout), the cluster is connected at step
``K = max_i |z_i|_1 <= floor(T / dt + 1.5)``, and no UAV touches a wall on the way.

**What is flown.** The planner flies its candidate plans in a private simulator and keeps, per
episode, the one that connects first; :class:`FlyToNavigator`'s own flight is one of them, so
the planner is never slower than it. Without disturbances the simulator is deterministic, so
the evaluation flies exactly what the planner chose.

**Tasks with jamming, losses, a separation or a horizon.** The planner also flies the rally
formation of :func:`uav_cluster.formations.rally_certificate` for the episode's own jammer: a
compact lattice formation with the separation, reached by assignment, that waits where needed
until the jammer is far enough for all its links to be up. Every plan is flown in the private
simulator with the episode's own jammer and losses (copied from the evaluated simulator), so a
chosen plan's outcome is the evaluation's. Each episode keeps a plan that succeeds (reaches the
target, or holds it at the horizon, without a wall or a collision), the one that first meets the
target. **Guarantee:** on a jamming task every episode has a certified rally formation (the env
redraws a jammer until it has one), so the planner's plan connects unless the rally flight
collides on the way; its success rate is measured, not assumed. The lower bounds below hold with
a jammer (it only takes links down), not with losses (fewer UAVs may connect sooner), and are -1
there.

**Lower bounds.** In every connected formation some link crosses every cut of the UAVs, and each
end of it moved at most ``v_max t``; so ``t >= (lambda - d) / (2 v_max)``, with ``lambda`` the
longest edge of the start's minimum spanning tree (the largest cut distance). This holds for
every policy in every action mode, since one step moves a UAV at most ``v_max dt``. For discrete
moves a UAV's displacement lies in an L1 ball, which makes a diagonal gap up to sqrt(3) times
longer to close: :func:`moves_lower_bound` is the same cut argument with that length. With the
planner's own steps the bound brackets each episode's optimum.


The package: :mod:`.bounds` (the lower bounds and the trees), :mod:`.socp` (the formations of candidate trees,
solved as one conic problem, and their rounding to the lattice), :mod:`.flight` (the plans of a batch of episodes,
flown in a private simulator) and :mod:`.controller` (:class:`CentralPlanner`, the gap to it).
"""

from uav_cluster.planner.bounds import (
    CONTINUOUS_SLACK,
    Norm,
    bottleneck_lower_bound,
    minimum_spanning_tree_edges,
    moves_lower_bound,
)
from uav_cluster.planner.controller import CentralPlanner, steps_ratio
from uav_cluster.planner.flight import (
    Flight,
    PlannedEpisodes,
    exhaustive_formation,
    goal_actions,
    plan_episodes,
    synchronised_rally,
    waypoints,
)
from uav_cluster.planner.socp import FormationSolution, round_to_lattice, solve_tree_formations

__all__ = [
    "CONTINUOUS_SLACK",
    "CentralPlanner",
    "Flight",
    "FormationSolution",
    "Norm",
    "PlannedEpisodes",
    "bottleneck_lower_bound",
    "exhaustive_formation",
    "goal_actions",
    "minimum_spanning_tree_edges",
    "moves_lower_bound",
    "plan_episodes",
    "round_to_lattice",
    "solve_tree_formations",
    "steps_ratio",
    "synchronised_rally",
    "waypoints",
]
