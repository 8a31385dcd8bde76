"""Which predicted pedestrian states obstruct the vehicle's lane (paper Sec. IV-C).

A predicted point obstructs the lane when its lateral extent ``[y - r, y + r]``
overlaps the lane ``[0, W_lane]``; its longitudinal target is ``x - r``. The radius r is
R_p (``obstruction_radius="pedestrian_radius"``) or, reproducing the reference code,
the point's v_x (``"velocity_x"``: the code reads column 2 of the prediction array).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from vpi_marl.layers.constant_velocity import (
    BatchedConstantVelocityPredictor,
    ConstantVelocityPredictor,
    ahead,
    times_ahead,
)
from vpi_marl.ops import clip, maximum, minimum, select
from vpi_marl.params import Params
from vpi_marl.protocols import PredictionFeed

if TYPE_CHECKING:
    from vpi_marl.batched.track import BatchedTrack


#: Up to this many predicted points (states x horizon) a batch is tested step by step.
WHOLE_HORIZON_POINTS = 65_536
#: A state whose step vy dt is under this many ulps of its distance to the lane's edge
#: is tested step by step: there rounding may move the first step by more than one.
ROUNDING_ULPS = 64
EPSILON = float(np.finfo(float).eps)


class ObstructionTest:
    """The lane-obstruction test of OAC and MPC, configured once from the parameters."""

    def __init__(self, params: Params) -> None:
        self.lane_width = params.lane_width
        self.use_velocity_x = params.obstruction_radius == "velocity_x"
        self.radius = params.ped_radius
        self.includes_current = params.obstruction_includes_current

    def radii(self, points: np.ndarray) -> np.ndarray | float:
        """The radius used for each point of ``points`` (``(..., n, 4)`` states)."""
        return points[..., 2] if self.use_velocity_x else self.radius

    def mask(self, points: np.ndarray) -> np.ndarray:
        """Boolean ``(..., n)``: which of ``points`` (``(..., n, 4)``) obstruct the lane.

        ``y + r > 0 and y - r < W``, written ``-r < y < W + r``.
        """
        obstructs: np.ndarray = self.obstructs(points[..., 1], self.radii(points))
        return obstructs

    def targets(self, points: np.ndarray) -> np.ndarray:
        """Longitudinal targets ``x - r`` [m] of ``points`` (``(..., n)`` of ``(..., n, 4)``)."""
        targets: np.ndarray = points[..., 0] - self.radii(points)
        return targets

    def first_of(self, points: np.ndarray, first_step: int) -> tuple[Any, Any, Any]:
        """``(hit, steps_ahead, target)`` of the first obstructing one of ``points``.

        ``points`` is ``(..., n, 4)``, its first row ``first_step`` steps ahead;
        ``steps_ahead`` and ``target`` are meaningless where ``hit`` is False.
        """
        obstructs = self.mask(points)
        index = obstructs.argmax(axis=-1)
        if points.ndim == 2:  # one episode: plain indexing, a tenth of the cost
            chosen = points[index]
            return bool(obstructs[index]), int(index) + first_step, float(self.targets(chosen))
        chosen = np.take_along_axis(points, index[..., None, None], axis=-2)[..., 0, :]
        return obstructs.any(axis=-1), index + first_step, self.targets(chosen)

    def _points(self, current: np.ndarray, predicted: np.ndarray) -> tuple[np.ndarray, int]:
        """The points to test, and how many steps ahead the first one is."""
        if self.includes_current:
            return np.concatenate((current[..., None, :], predicted), axis=-2), 0
        return predicted, 1

    def first_in(self, current: np.ndarray, predicted: np.ndarray) -> tuple[Any, Any, Any]:
        """:meth:`first_of` on the current states and their prediction.

        ``current`` ``(..., 4)`` (tested only with ``obstruction_includes_current``),
        ``predicted`` ``(..., horizon, 4)``.
        """
        return self.first_of(*self._points(current, predicted))

    def first_ahead(
        self, x: Any, y: Any, vx: Any, vy: Any, times: np.ndarray
    ) -> tuple[Any, Any, Any]:
        """:meth:`first_of` on the constant-velocity prediction of ``(x, y, vx, vy)``.

        The same points and the same test, without building the ``(..., horizon, 4)``
        prediction: each predicted ``y`` is :func:`~vpi_marl.layers.constant_velocity.ahead`
        of the state, ``times`` (``n dt``, n = 1..horizon) along a new leading axis, and
        the radius is the state's (the prediction keeps v_x); the target's ``x`` is
        computed at the first obstructing step only. Floats (one episode: the steps in
        turn) or ``(...)`` arrays (:meth:`_first_steps`; ``steps_ahead`` 0 where none).
        """
        r = vx if self.use_velocity_x else self.radius
        if type(y) is float:  # one episode: the points in turn, up to the first
            if self.includes_current and self.obstructs(y, r):
                return True, 0, x - r
            for n, t in enumerate(times.tolist(), 1):
                if self.obstructs(ahead(y, vy, t), r):
                    return True, n, ahead(x, vx, t) - r
            return False, 0, 0.0
        steps = self._first_steps(y, vy, r, times)
        hit = steps > 0
        target = ahead(x, vx, times[steps - 1]) - r  # where none: of the last step
        if not self.includes_current:
            return hit, steps, target
        now = self.obstructs(y, r)
        return hit | now, select(now, 0, steps), select(now, x - r, target)

    def _first_steps(self, y: np.ndarray, vy: np.ndarray, r: Any, times: np.ndarray) -> np.ndarray:
        """The first step n (1..horizon) whose predicted point obstructs; 0 where none does.

        The predicted y, ``ahead(y, vy, n dt)``, runs monotonically along the horizon (as
        rounding is monotonic), so the obstructing steps are one run of consecutive n:
        the first step's point and the last one's tell where it is 1 and where it is 0
        (the run would lie between them), and only the states whose run starts later
        are searched (:meth:`_first_steps_later`).
        """
        first_y, last_y = ahead(y, vy, times[0]), ahead(y, vy, times[-1])
        now = self.obstructs(first_y, r)
        first: np.ndarray = now.astype(np.int64)
        between = self.overlaps(minimum(first_y, last_y), maximum(first_y, last_y), r)
        later = (between & ~now).reshape(-1).nonzero()[0]
        if later.size:
            _search_states(self._first_steps_later, first, later, y, vy, r, times)
        return first

    def _first_steps_later(
        self, y: np.ndarray, vy: np.ndarray, r: Any, times: np.ndarray
    ) -> np.ndarray:
        """:meth:`_first_steps` of ``(states,)`` arrays whose first step does not obstruct.

        Few (up to :data:`WHOLE_HORIZON_POINTS` points) are tested on every step.

        Of many (over :data:`WHOLE_HORIZON_POINTS` points), the first step is where y
        crosses into ``(-r, W + r)``: the solution of the linear equation, rounded up,
        give or take one step of rounding. The three steps around it are tested exactly
        as the per-episode loop tests each step, so the answer is that loop's to the bit,
        without moving every state along the whole horizon. The states whose step
        ``vy dt`` is within a few ulps of their distance to the edge (rounding could move
        the crossing by more than a step) are tested on every step instead.
        """
        horizon = len(times)
        if np.size(y) * horizon <= WHOLE_HORIZON_POINTS:
            return self._first_steps_on_every_step(y, vy, r, times)
        entry = np.where(vy > 0.0, -r, self.lane_width + r)
        step = vy * times[0]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            guess = np.floor((entry - y) / step) + 1.0
        guess = np.where(np.isfinite(guess), guess, 1.0)
        guess = clip(guess, 1.0, float(horizon)).astype(np.int64)
        first = np.zeros(np.shape(guess), dtype=np.int64)
        for offset in (-1, 0, 1):
            n = clip(guess + offset, 1, horizon)
            found = (first == 0) & self.obstructs(ahead(y, vy, times[n - 1]), r)
            first = np.where(found, n, first)
        scale = np.maximum(np.abs(y), np.abs(entry))
        delicate = np.flatnonzero((np.abs(step) < ROUNDING_ULPS * EPSILON * scale) & (step != 0))
        if delicate.size:
            _search_states(self._first_steps_on_every_step, first, delicate, y, vy, r, times)
        return first

    def _first_steps_on_every_step(
        self, y: np.ndarray, vy: np.ndarray, r: Any, times: np.ndarray
    ) -> np.ndarray:
        """:meth:`_first_steps_later` by testing every step of the horizon at once."""
        index = self.obstructs(ahead(y, vy, times[:, None]), r).argmax(axis=0)
        first: np.ndarray = index + (index > 0)  # 0: none (the first step does not obstruct)
        return first

    def within_reach(
        self, y: Any, vx: Any, vy: Any, times: np.ndarray, now: tuple[Any, Any] | None = None
    ) -> Any:
        """Whether the constant-velocity prediction of ``(y, vy)`` may obstruct the lane.

        False where :meth:`first_ahead` must find no obstruction over ``times``: its
        predicted y stays out of ``(-r, W + r)`` from the first step to the last.
        ``now`` is the current state's ``(y, vx)`` where the prediction starts from
        another state (a filter's estimate; :meth:`first_in`), else ``(y, vx)``.
        """
        r = vx if self.use_velocity_x else self.radius
        first, last = ahead(y, vy, times[0]), ahead(y, vy, times[-1])
        reach = self.overlaps(minimum(first, last), maximum(first, last), r)
        if self.includes_current:
            now_y, now_vx = (y, vx) if now is None else now
            reach = reach | self.obstructs(now_y, now_vx if self.use_velocity_x else self.radius)
        return reach

    def obstructs(self, y: Any, r: Any) -> Any:
        """Whether points at ``y`` of radius ``r`` obstruct the lane (see :meth:`mask`)."""
        return self.overlaps(y, y, r)

    def overlaps(self, low: Any, high: Any, r: Any) -> Any:
        """Whether some point in ``[low, high]`` of radius ``r`` would obstruct the lane."""
        return (-r < high) & (low < self.lane_width + r)

    def first(self, track: PredictionFeed) -> tuple[int, float] | None:
        """``(steps_ahead, target)`` of the first obstructing point of ``track``, or None.

        ``steps_ahead`` is 0 for the current state (tested only when
        ``obstruction_includes_current``), n for the n-th predicted state. The
        constant-velocity predictor's points are tested without building them
        (:meth:`first_ahead`).
        """
        if type(getattr(track, "predictor", None)) is ConstantVelocityPredictor:
            times = times_ahead(track.horizon, track.dt)  # type: ignore[attr-defined]
            hit, steps, target = self.first_ahead(track.x, track.y, track.vx, track.vy, times)
            return (int(steps), float(target)) if hit else None
        if not track.all_seen:  # not perceived yet: nothing to predict
            return None
        hit, steps, target = self.first_in(track.current(), track.predicted())
        return (steps, target) if hit else None

    def first_batch(self, track: BatchedTrack) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`first` for B episodes: ``(hit, steps_ahead, target)``, ``(B, n_ped)`` each."""
        if type(track.predictor) is BatchedConstantVelocityPredictor:
            times = times_ahead(track.horizon, track.dt)
            hit, steps, target = self.first_ahead(track.x, track.y, track.vx, track.vy, times)
        else:
            hit, steps, target = self.first_in(track.current(), track.predicted())
        if not track.all_seen:  # no obstruction where the pedestrian is not perceived yet
            hit = np.asarray(hit) & ~track.waiting[:, None]
        return np.asarray(hit), np.asarray(steps), np.asarray(target)


def _search_states(
    search: Callable[[np.ndarray, np.ndarray, Any, np.ndarray], np.ndarray],
    first: np.ndarray,
    states: np.ndarray,
    y: np.ndarray,
    vy: np.ndarray,
    r: Any,
    times: np.ndarray,
) -> None:
    """Write ``search``'s first steps of the ``states`` (flat indices) into ``first``."""
    r_states = r.reshape(-1)[states] if isinstance(r, np.ndarray) else r
    first.reshape(-1)[states] = search(
        y.reshape(-1)[states], vy.reshape(-1)[states], r_states, times
    )
