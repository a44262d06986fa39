"""A probe: what a test beyond the protocol's metrics needs from a batch rollout, for rgmt's
policies and for peers alike (the topple test, :mod:`rgmt.evaluation.topple`).

The two evaluators (:func:`rgmt.evaluation.rollout._roll_batch` and the peers'
``_roll_peer_batch``) call it at the same points of every control step, so one probe measures
both kinds of policy the same way:

* ``kick(t, root_quat)`` before control step ``t``: a root velocity change ``[n, 6]`` (linear in
  the world frame, angular in the body frame, MuJoCo's free-joint convention) added to the state,
  or None;
* ``observe(t, body_pos, ref_body_pos, root_quat)`` after it: the bodies of robot and reference
  (the library's body order, world frame) and the robot's root quaternion (wxyz), CPU float64;
* ``hold(t)`` after that: the episodes ``[n]`` (bool) whose reference stays at its frame during
  the next control step (a motion source that pauses), or None for none;
* ``recover(t)`` (optional, rgmt's env only) after that: the episodes ``[n]`` found fallen at
  ``t``, whose recovery the env starts (``G1TrackingEnv.begin_recovery``: its window and, for a
  policy trained with one, a get-up reference), or None.

With ``keep_fallen`` the rollout goes on simulating episodes past the paper's fall criterion
(the protocol's metrics still stop at the fall).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from torch import Tensor

__all__ = ["RolloutProbe"]


@runtime_checkable
class RolloutProbe(Protocol):
    keep_fallen: bool

    def kick(self, t: int, root_quat: Tensor) -> Tensor | None: ...

    def observe(self, t: int, body_pos: Tensor, ref_body_pos: Tensor, root_quat: Tensor) -> None: ...

    def hold(self, t: int) -> Tensor | None: ...
