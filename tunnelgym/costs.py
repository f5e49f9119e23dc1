"""Costs of one step (docs/environment.md, 'Actions and works' and 'Reward, costs and incidents'), pure
functions, CNY.

Delay of one train through a restriction zone of length L_z at v_r below the line speed v0:

    dt = (L_z + L_train)(1/v_r - 1/v0) + (v0 - v_r)^2 / (2 v0) (1/a + 1/b)

(braking from v0 to v_r before the zone at b, running the zone until the train's tail has left
it, accelerating back at a). A zone is a maximal run of adjacent sections restricted to the
same speed; adjacent zones at different speeds are counted as separate zones (each with its own
braking and acceleration: an upper bound of the exact running-time loss).

A safety incident is priced as the operator's response (:func:`incident_cost_cny`): the risk
penalty P plus a closure of the section for inspection of h_c hours at the closure cost per hour

    c_h = (trains/day x passengers / operating hours) x detour time x value of time + bus bridge cost/h

(every passenger who would have crossed the section rides the replacement bus). A line closed for
good (an episode ended at an incident with ``safety.terminate_on_incident``) costs
c_h x operating hours x days per step each month left (:func:`closed_line_cost_per_step`).
"""

from __future__ import annotations

import numpy as np

from solver.config import jit

from .scenario import CostSpec, SafetySpec

SECONDS_PER_HOUR = 3600.0


def restriction_delay_s(zone_length_m: float, restricted_kmh: float, line_kmh: float,
                        train_length_m: float, acceleration_m_s2: float,
                        deceleration_m_s2: float) -> float:
    """Running-time loss dt (s) of one train through one restriction zone (formula above)."""
    v0, vr = line_kmh / 3.6, restricted_kmh / 3.6
    if vr >= v0:
        return 0.0
    return ((zone_length_m + train_length_m) * (1.0 / vr - 1.0 / v0)
            + (v0 - vr) ** 2 / (2.0 * v0) * (1.0 / acceleration_m_s2 + 1.0 / deceleration_m_s2))


def restriction_zones(speed_kmh: np.ndarray, line_kmh: float) -> list[tuple[int, int, float]]:
    """Maximal runs (first section, last section + 1, speed) of equal speed below the line speed."""
    zones = []
    i, n = 0, len(speed_kmh)
    while i < n:
        v = float(speed_kmh[i])
        j = i + 1
        while j < n and float(speed_kmh[j]) == v:
            j += 1
        if v < line_kmh:
            zones.append((i, j, v))
        i = j
    return zones


def delay_cost_cny(speed_kmh: np.ndarray, line_kmh: float, section_length_m: float,
                   c: CostSpec) -> tuple[float, float]:
    """(delay per train in s, its cost over one step in CNY).

    cost = sum_zones dt x trains/day x days x (passengers x value of time + train-hour cost) / 3600.
    """
    dt = sum(restriction_delay_s((j - i) * section_length_m, v, line_kmh, c.train_length_m,
                                 c.acceleration_m_s2, c.deceleration_m_s2)
             for i, j, v in restriction_zones(speed_kmh, line_kmh))
    return dt, dt * delay_cost_per_second(c)


def delay_cost_per_second(c: CostSpec) -> float:
    """CNY per second of delay per train over one step (:func:`delay_cost_cny`'s factor)."""
    return (c.trains_per_day * c.days_per_step
            * (c.passengers_per_train * c.value_of_time_cny_per_h + c.train_hour_cny)
            / SECONDS_PER_HOUR)


@jit
def _zone_delay_sum(speed_kmh: np.ndarray, level: np.ndarray, table: np.ndarray, line_kmh: float):
    """Sum over the zones of :func:`restriction_zones` (in order) of table[zone sections, level]."""
    dt = 0.0
    n = speed_kmh.shape[0]
    i = 0
    while i < n:
        v = speed_kmh[i]
        j = i + 1
        while j < n and speed_kmh[j] == v:
            j += 1
        if v < line_kmh:
            dt += table[j - i, level[i]]
        i = j
    return dt


class DelayTable:
    """:func:`delay_cost_cny` for one line, its zone delays tabulated once.

    ``table[k, l]`` = :func:`restriction_delay_s` of a zone of k sections at level l; a step's
    delay is the sum over its zones in order, the same numbers as :func:`delay_cost_cny`.
    """

    def __init__(self, levels_kmh: np.ndarray, n_sections: int, section_length_m: float, c: CostSpec) -> None:
        self.levels_kmh = np.asarray(levels_kmh, float)
        self.line_kmh = self.levels_kmh[0]
        self.table = np.zeros((n_sections + 1, self.levels_kmh.size))
        for k in range(1, n_sections + 1):
            for lv, v in enumerate(self.levels_kmh.tolist()):
                if v < self.line_kmh:
                    self.table[k, lv] = restriction_delay_s(
                        k * section_length_m, v, self.line_kmh, c.train_length_m,
                        c.acceleration_m_s2, c.deceleration_m_s2)
        self.per_second = delay_cost_per_second(c)

    def __call__(self, level: np.ndarray) -> tuple[float, float]:
        """(delay per train in s, its cost over one step in CNY) at these speed levels."""
        dt = _zone_delay_sum(self.levels_kmh[level], level, self.table, self.line_kmh)
        return dt, dt * self.per_second


def comfort_cost_cny(exceeding: np.ndarray, c: CostSpec) -> float:
    """Passenger passages over the comfort limit x cost per passage: every passenger of every
    train of the step crosses each exceeding section once."""
    return comfort_cost_of_count(int(np.count_nonzero(exceeding)), c)


def comfort_cost_of_count(n_exceeding: int, c: CostSpec) -> float:
    """:func:`comfort_cost_cny` of ``n_exceeding`` sections over the comfort limit."""
    passages = c.trains_per_day * c.days_per_step * c.passengers_per_train
    return float(n_exceeding) * passages * c.comfort_cost_per_passage_cny


def closure_cost_per_hour(c: CostSpec) -> float:
    """c_h (CNY/h) of a section closed to trains: passengers per hour x detour time x value of time
    + the bus bridge's operating cost per hour (module docstring)."""
    passengers_per_hour = c.trains_per_day * c.passengers_per_train / c.operating_hours_per_day
    return passengers_per_hour * c.bus_bridge_detour_h * c.value_of_time_cny_per_h + c.bus_bridge_cny_per_h


def incident_cost_cny(c: CostSpec, s: SafetySpec) -> float:
    """The operator's response to one incident (CNY): penalty + closure_hours x c_h."""
    return s.incident_penalty_cny + s.closure_hours * closure_cost_per_hour(c)


def closed_line_cost_per_step(c: CostSpec) -> float:
    """A month (one step) of a line closed for good (CNY): c_h x operating hours x days per step."""
    return closure_cost_per_hour(c) * c.operating_hours_per_day * c.days_per_step


def cells_touched(change_m: np.ndarray, cell_points: int, threshold_m: float) -> int:
    """Number of cells (``cell_points`` grid points each) where |change| exceeds the threshold."""
    n = change_m.size // cell_points * cell_points
    a = np.abs(change_m[:n]).reshape(-1, cell_points).max(axis=1)
    extra = np.abs(change_m[n:]).max() if change_m.size > n else 0.0
    return int(np.count_nonzero(a > threshold_m)) + int(extra > threshold_m)
