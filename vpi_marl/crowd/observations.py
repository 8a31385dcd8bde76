"""What each agent of a crowd observes: fixed-size arrays of itself and its nearest others.

``(B, n_ped, PEDESTRIAN_OBS)`` and ``(B, n_veh, VEHICLE_OBS)`` float32 for B crowds at
once (the layout is the card's in :mod:`vpi_marl.crowd_crossing_v0`). The nearest
others fill fixed slots, nearest first; empty slots are zero with their mask 0.
"""

from __future__ import annotations

import numpy as np

from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.pedestrians import progress

NEAREST_VEHICLES = 4
NEAREST_PEDESTRIANS = 4
WATCHED_PEDESTRIANS = 6
#: The leader gap is observed up to this [m]; beyond it (or without a leader) this.
LEADER_GAP_CAP = 100.0
PEDESTRIAN_OBS = 8 + 5 * NEAREST_VEHICLES + 5 * NEAREST_PEDESTRIANS
VEHICLE_OBS = 9 + 5 * WATCHED_PEDESTRIANS


def nearest(distance: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the ``count`` smallest entries of the last axis, and which are finite.

    Ties keep their order; with fewer than ``count`` entries the rest are index 0,
    masked out.
    """
    order = np.argsort(distance, axis=-1, kind="stable")[..., :count]
    mask = np.isfinite(np.take_along_axis(distance, order, -1))
    missing = count - order.shape[-1]
    if missing > 0:
        pad = [(0, 0)] * (distance.ndim - 1) + [(0, missing)]
        order, mask = np.pad(order, pad), np.pad(mask, pad)
    return order, mask


def slots(fields: np.ndarray, order: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``fields`` ``(B, n, m, f)`` picked at ``order`` ``(B, n, k)``: ``(B, n, k * (f + 1))``.

    Each slot is its ``f`` fields then its mask, zero where masked out.
    """
    chosen = np.take_along_axis(fields, np.minimum(order, fields.shape[2] - 1)[..., None], 2)
    chosen = np.where(mask[..., None], chosen, 0.0)
    out = np.concatenate((chosen, mask[..., None]), axis=-1)
    return out.reshape(*out.shape[:2], -1)


def pedestrian_observations(sim: CrowdSimulation) -> np.ndarray:
    """Every pedestrian's observation, ``(B, n_ped, PEDESTRIAN_OBS)`` float32."""
    w, road = sim.world, sim.road
    far = sim.from_far_side
    side = np.where(far, -1.0, 1.0)
    q = progress(w.ped_y, far, road.width)
    present = sim.present
    own = np.stack(
        (
            side * w.ped_x,
            q,
            side * w.ped_vx,
            side * w.ped_vy,
            w.ped_desired_speed,
            present.astype(float),
            sim.pedestrians.lane / road.lanes,
            np.full(q.shape, road.width),
        ),
        axis=-1,
    )
    parts = [own]
    s = side[..., None]
    if sim.n_veh:
        distance = sim.distances()
        x_min, x_max, y_min, y_max = sim.frames.boxes(w.veh_s)
        cx, cy = 0.5 * (x_min + x_max), 0.5 * (y_min + y_max)
        along = (sim.frames.direction * w.veh_v)[:, None, :]
        fields = np.stack(
            (
                s * (cx[:, None, :] - w.ped_x[..., None]),
                s * (cy[:, None, :] - w.ped_y[..., None]),
                s * along,
                np.where(np.isfinite(distance), distance, 0.0),
            ),
            axis=-1,
        )
        parts.append(slots(fields, *nearest(distance, NEAREST_VEHICLES)))
    else:
        parts.append(np.zeros((*q.shape, 5 * NEAREST_VEHICLES)))
    dx = w.ped_x[:, None, :] - w.ped_x[..., None]
    dy = w.ped_y[:, None, :] - w.ped_y[..., None]
    others = present[:, None, :] & present[..., None] & ~np.eye(sim.n_ped, dtype=bool)
    apart = np.where(others, np.hypot(dx, dy), np.inf)
    fields = np.stack(
        (
            s * dx,
            s * dy,
            s * (w.ped_vx[:, None, :] - w.ped_vx[..., None]),
            s * (w.ped_vy[:, None, :] - w.ped_vy[..., None]),
        ),
        axis=-1,
    )
    parts.append(slots(fields, *nearest(apart, NEAREST_PEDESTRIANS)))
    table: np.ndarray = np.concatenate(parts, axis=-1).astype(np.float32)
    return table


def vehicle_observations(sim: CrowdSimulation) -> np.ndarray:
    """Every vehicle's observation, ``(B, n_veh, VEHICLE_OBS)`` float32."""
    w, frames = sim.world, sim.frames
    front = w.veh_s + sim.params.front_overhang
    gap, speed = frames.leaders(w.veh_s, w.veh_v)
    has = np.isfinite(gap)
    own = np.stack(
        (
            front,
            w.veh_v,
            w.veh_desired_speed,
            w.veh_u,
            np.broadcast_to(frames.direction, front.shape),
            np.broadcast_to(frames.lane.astype(float), front.shape),
            np.where(has, np.minimum(gap, LEADER_GAP_CAP), LEADER_GAP_CAP),
            speed,
            has.astype(float),
        ),
        axis=-1,
    )
    x, y, vx, vy = frames.to_lane(w.ped_x, w.ped_y, w.ped_vx, w.ped_vy)
    ahead = x - front[..., None]
    distance = np.where(sim.perceived, np.hypot(ahead, y - 0.5 * sim.road.lane_width), np.inf)
    fields = np.stack((ahead, y, vx, vy), axis=-1)
    watched = slots(fields, *nearest(distance, WATCHED_PEDESTRIANS))
    table: np.ndarray = np.concatenate((own, watched), axis=-1).astype(np.float32)
    return table


def global_state(sim: CrowdSimulation) -> np.ndarray:
    """The global state of every crowd, ``(B, 5 n_ped + 3 n_veh + 1)`` float32.

    Every pedestrian's ``[x, y, vx, vy, present]``, every vehicle's ``[s, v, u]`` (lane
    frame), then t.
    """
    w = sim.world
    ped = np.stack((w.ped_x, w.ped_y, w.ped_vx, w.ped_vy, sim.present.astype(float)), -1)
    veh = np.stack((w.veh_s, w.veh_v, w.veh_u), -1)
    b = len(w.t)
    state = np.concatenate((ped.reshape(b, -1), veh.reshape(b, -1), w.t[:, None]), axis=1)
    out: np.ndarray = state.astype(np.float32)
    return out
