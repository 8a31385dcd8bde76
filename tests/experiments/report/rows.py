"""Hand-made results-store rows in the shape of the paper's Fig. 5 (d_front,0 = 21.5 m).

:func:`paper_like` makes 12 pedestrians per cell: replicates 0-5 yield (tau_gap above
the initial gap d_front,0 / speed; minimum distance about 1.1 m, kerb to the vehicle's
side), 6-11 do not (tau_gap below it); VKC collides with replicates 7, 9 and 11 at the
speeds >= 8 m/s; OAC keeps the largest distance and brakes hardest; MPC is smooth, less
efficient than OAC at high speed and more at low speed. Values vary a little with the
replicate, so the bootstrap intervals are not single points; every claim holds.
"""

from vpi_marl.experiments.store import COLUMN_NAMES

SPEEDS = (2.0, 4.0, 8.0, 10.0)
CONTROLLERS = ("vkc", "oac", "mpc")
REPLICATES = 12
#: Replicates from this one on do not yield.
NOT_YIELDING_FROM = 6
NOT_YIELDING_DISTANCE = {"vkc": 1.0, "oac": 3.0, "mpc": 2.0}
MAX_ACCEL = {"vkc": 0.5, "oac": 6.0, "mpc": 2.0}
SPEED_RATIO = {"vkc": 0.99, "oac": 0.95, "mpc": 0.9}
MEAN_SPEED = {(10.0, "oac"): 9.5, (10.0, "mpc"): 7.5, (2.0, "oac"): 1.90, (2.0, "mpc"): 1.95}
EFFICIENCY = {"vkc": 0.99, "oac": 0.95, "mpc": 0.9}
LOW_SPEED_EFFICIENCY = {"vkc": 0.99, "oac": 0.85, "mpc": 0.92}


def jitter(replicate, scale=0.01):
    """A small deterministic spread over the replicates (0 to 4 x ``scale``)."""
    return scale * ((7 * replicate) % 5)


def row(condition, d_front, speed, replicate, **overrides):
    """One results-store row with every column (defaults: a yielding pedestrian)."""
    out = dict.fromkeys(COLUMN_NAMES)
    out.update(
        condition=condition,
        d_front=d_front,
        speed=speed,
        replicate=replicate,
        seed=0,
        gap_threshold=3.0 + replicate,
        ped_desired_speed=1.4,
        error=None,
        collided=0,
        min_distance=1.10,
        mean_speed=speed * SPEED_RATIO.get(condition, 1.0),
        max_abs_accel=MAX_ACCEL.get(condition, 1.0),
        min_vehicle_speed=speed * 0.5,
        crossing_start_time=4.0,
        yielded="pedestrian",
        waiting_time=2.0,
        accepted_gap=5.0,
        crossing_duration=7.0,
        post_encroachment_time=3.0,
        mpc_infeasible_steps=0,
        final_ped_state="finish",
        steps=100,
        duration=10.0,
    )
    out.update(overrides)
    return out


def paper_like(d_front=21.5, speeds=SPEEDS, controllers=CONTROLLERS, names=None):
    """Rows where every claim holds; ``names`` renames the controllers' conditions."""
    rows = []
    for speed in speeds:
        gap = d_front / speed
        for controller in controllers:
            mean_speed = MEAN_SPEED.get((speed, controller), speed * SPEED_RATIO[controller])
            efficiency = (LOW_SPEED_EFFICIENCY if speed == min(speeds) else EFFICIENCY)[controller]
            for replicate in range(REPLICATES):
                spread = jitter(replicate)
                values = {
                    "mean_speed": mean_speed,
                    "efficiency": efficiency - spread,
                    "max_abs_accel": MAX_ACCEL[controller] + spread,
                    "gap_threshold": gap + 1.0 + spread,
                    "min_distance": 1.10 + spread,
                }
                if replicate >= NOT_YIELDING_FROM:
                    values.update(
                        yielded="vehicle",
                        waiting_time=0.0,
                        gap_threshold=gap - 1.0 - spread,
                        min_distance=NOT_YIELDING_DISTANCE[controller] + spread,
                    )
                if controller == "vkc" and speed >= 8.0 and replicate in (7, 9, 11):
                    values.update(collided=1, yielded="collision", min_distance=0.0)
                name = (names or {}).get(controller, controller)
                rows.append(row(name, d_front, speed, replicate, **values))
    return rows


def failed(condition, d_front, speed, replicate):
    """A failed episode: error set, garbage in the metric columns."""
    return row(
        condition,
        d_front,
        speed,
        replicate,
        error="Traceback ...\nRuntimeError: plugin exploded",
        collided=1,
        min_distance=99.0,
        mean_speed=-50.0,
        max_abs_accel=99.0,
        yielded="collision",
    )


def edit(rows, test, **values):
    """``rows`` with ``values`` set in the ones that pass ``test``."""
    return [dict(r, **values) if test(r) else r for r in rows]
