"""Lane coordinates of many positions at once, rounded exactly as highway-env's lane methods.

highway-env asks each lane, one position at a time, for `local_coordinates` (closest-lane
lookup, neighbour search, controllers). Here a `LaneTable` holds the geometry of every lane of
a network in arrays, and a `LaneView` computes the coordinates of a set of positions on all
lanes with a few numpy calls. Exactness rests on four facts, each checked against numpy's own
code:

* `+ - * / %`, `abs`, `sqrt` and comparisons are correctly rounded IEEE operations: numpy
  arrays, numpy scalars and Python floats give the same bits. (Float `%` is `npy_divmod` in
  numpy and `float_rem` in CPython, the same fmod-and-adjust algorithm.)
* `np.dot` of two float64 2-vectors is `cblas_ddot` through numpy's `DOUBLE_dot`, which may
  use a fused multiply-add (it does on AVX2/AVX-512 OpenBLAS kernels), so it is *not*
  `a*b + c*d`. `np.vecdot` over a stack of 2-vectors calls the same `DOUBLE_dot` on each row,
  so it gives `np.dot`'s bits; and `np.linalg.norm` of a 2-vector is `sqrt(x.dot(x))`.
* Transcendental functions (`arctan2`, `sin`, `cos`, `arctan`) are called on scalars, exactly
  as highway-env calls them, wherever their value must be exact: numpy's vectorised loops
  (SVML, Highway) are free to round differently from its scalar path and from `math`.
* Where an array version of a transcendental function is used (sine lanes), its result only
  ever serves as an estimate within `ESTIMATE_TOLERANCE` of the exact value; any decision
  closer than that to a threshold is taken again with the exact scalar formula.

Lanes of other types than `StraightLane`, `SineLane` and `CircularLane` make the table
unsupported, and the fast classes then fall back to highway-env's code.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.road.lane import AbstractLane, CircularLane, SineLane, StraightLane

#: Bound on |estimate - exact| for the sine-lane values computed with array trigonometry.
#: The true error is a few ulps of quantities below 1e3 m (about 1e-13 m); the bound is many
#: orders of magnitude above it and below anything a trajectory could resolve.
ESTIMATE_TOLERANCE = 1e-7

_TWO_PI = 2 * np.pi
_SUPPORTED = (StraightLane, SineLane, CircularLane)


def _wrap_to_pi(x):
    """`highway_env.utils.wrap_to_pi`, written out so that it also runs on arrays."""
    return ((x + np.pi) % _TWO_PI) - np.pi


class LaneTable:
    """The lanes of a road network, in the network's iteration order, as geometry arrays.

    The column of a lane is its position in `RoadNetwork.get_closest_lane_index`'s list, so
    that ties between lanes are broken as `np.argmin` breaks them there (first index).
    """

    def __init__(self, graph: dict) -> None:
        self.graph = graph
        self.indexes: list[tuple] = []
        self.lanes: list[AbstractLane] = []
        for _from, to_dict in graph.items():
            for _to, lanes in to_dict.items():
                for _id, lane in enumerate(lanes):
                    self.indexes.append((_from, _to, _id))
                    self.lanes.append(lane)
        self.column_of = {id(lane): col for col, lane in enumerate(self.lanes)}
        self.supported = all(type(lane) in _SUPPORTED for lane in self.lanes)
        self._search_lanes: dict = {}
        if self.supported:
            self._build_arrays()

    def __reduce__(self):
        # The table indexes lanes by identity: a copy (deepcopy, pickle) is rebuilt from the
        # copied graph rather than carrying the original lanes' ids.
        return (LaneTable, (self.graph,))

    def _build_arrays(self) -> None:
        lanes = self.lanes
        count = len(lanes)
        self.length = np.array([lane.length for lane in lanes], dtype=float)
        self.on_lane_lateral = np.array([lane.width / 2 + 1 for lane in lanes], dtype=float)
        self.vehicle_length = np.array([lane.VEHICLE_LENGTH for lane in lanes], dtype=float)
        self.sine_mask = np.array([type(lane) is SineLane for lane in lanes])
        # Circular lanes, grouped by centre: a position's polar angle and radius are computed
        # once per centre (the roundabout has a single one) and shared by its lanes.
        groups: list[tuple[np.ndarray, list[int]]] = []
        for c in range(count):
            if type(lanes[c]) is not CircularLane:
                continue
            center = lanes[c].center
            for known, cols in groups:
                if known.dtype == center.dtype and np.array_equal(known, center):
                    cols.append(c)
                    break
            else:
                groups.append((center, [c]))
        self.circle_groups = [
            (
                center,  # a lane's own array, so that `position - center` is the same
                np.array(cols),
                np.array([lanes[c].start_phase for c in cols], dtype=float),
                np.array([lanes[c].radius for c in cols], dtype=float),
                np.array([lanes[c].direction for c in cols], dtype=float),
            )
            for center, cols in groups
        ]
        # Straight and sine lanes share the straight frame (start, direction, normal).
        frames = [c for c in range(count) if type(lanes[c]) in (StraightLane, SineLane)]
        self.frame_cols = np.array(frames, dtype=int)
        self.frame_start = np.array([lanes[c].start for c in frames], dtype=float).reshape(-1, 2)
        self.frame_direction = np.array([lanes[c].direction for c in frames]).reshape(-1, 2)
        self.frame_lateral = np.array([lanes[c].direction_lateral for c in frames]).reshape(-1, 2)
        self.frame_heading = np.array([lanes[c].heading for c in frames], dtype=float)
        sines = [k for k, c in enumerate(frames) if type(lanes[c]) is SineLane]
        self.sine_frames = np.array(sines, dtype=int)
        self.sine_cols = self.frame_cols[self.sine_frames] if sines else np.array([], dtype=int)
        sine_lanes = [lanes[c] for c in self.sine_cols]
        self.sine_amplitude = np.array([lane.amplitude for lane in sine_lanes], dtype=float)
        self.sine_pulsation = np.array([lane.pulsation for lane in sine_lanes], dtype=float)
        self.sine_phase = np.array([lane.phase for lane in sine_lanes], dtype=float)
        self.is_sine = self.sine_mask.tolist()
        self.frame_of = {c: k for k, c in enumerate(frames)}
        # Lane headings as `heading_at` computes them, from Python floats (same values).
        self._heading_params = []
        for lane in lanes:
            if type(lane) is CircularLane:
                params = (2, lane.direction, lane.radius, lane.start_phase, np.pi / 2 * lane.direction)
            elif type(lane) is SineLane:
                params = (1, lane.heading, lane.amplitude * lane.pulsation, lane.pulsation, lane.phase)
            else:
                params = (0, lane.heading)
            params = tuple(float(x) if isinstance(x, np.floating) else x for x in params)
            self._heading_params.append(params)

    def heading_at(self, col: int, longitudinal: float) -> float:
        """Exactly `lanes[col].heading_at(longitudinal)`: the same operations, in order."""
        params = self._heading_params[col]
        kind = params[0]
        if kind == 0:  # StraightLane
            return params[1]
        if kind == 2:  # CircularLane: phi = direction * s / radius + start; phi + pi/2 * direction
            return params[1] * longitudinal / params[2] + params[3] + params[4]
        # SineLane: heading + arctan(amplitude * pulsation * cos(pulsation * s + phase))
        return params[1] + np.arctan(params[2] * np.cos(params[3] * longitudinal + params[4]))

    def search_lanes(self, lane_index: tuple, connected: bool) -> list[tuple[int, float]]:
        """The (column, longitudinal offset) list that `Road.neighbour_vehicles` searches.

        Built by the same code as highway-env's (same lanes, same order, same offsets), once
        per lane index, since the network does not change.
        """
        key = (lane_index, connected)
        found = self._search_lanes.get(key)
        if found is None:
            found = [
                (self.column_of[id(lane)], offset)
                for lane, offset in _lanes_offsets(self.graph, lane_index, connected)
            ]
            self._search_lanes[key] = found
        return found


def _lanes_offsets(graph: dict, lane_index: tuple, connected: bool) -> list:
    """`Road.neighbour_vehicles`'s list of searched lanes, as highway-env 1.12 builds it."""
    _from, _to, _id = lane_index
    lane = graph[_from][_to][_id if _id is not None else 0]
    lanes_offsets = [(lane, 0)]
    if connected:
        for next_lanes in graph.get(_to, {}).values():
            if _id < len(next_lanes):
                lanes_offsets.append((next_lanes[_id], lane.length))
            elif next_lanes:
                lanes_offsets.append((next_lanes[0], lane.length))
        for to_dict in graph.values():
            if _from in to_dict:
                prev_lanes = to_dict[_from]
                if _id < len(prev_lanes):
                    prev_lane = prev_lanes[_id]
                elif prev_lanes:
                    prev_lane = prev_lanes[0]
                else:
                    continue
                lanes_offsets.append((prev_lane, -prev_lane.length))
    return lanes_offsets


class LaneView:
    """Coordinates of fixed positions on every lane of a `LaneTable`.

    `longitudinal[i][c]` is exactly `lanes[c].local_coordinates(positions[i])[0]`, and so is
    the lateral coordinate on straight and circular lanes. On sine lanes the lateral
    coordinate needs `np.sin` of the longitudinal one: the array holds an estimate, and
    `lateral(i, c)` returns the exact value.
    """

    def __init__(self, table: LaneTable, positions: np.ndarray) -> None:
        self.table = table
        self.positions = positions
        n = len(positions)
        count = len(table.lanes)
        longitudinal = np.empty((n, count))
        lateral = np.empty((n, count))
        for center, cols, start, radius, direction in table.circle_groups:
            # CircularLane.local_coordinates, lane by lane but with the polar angle and the
            # radius of each position computed once.
            delta = positions - center
            phi = np.array([np.arctan2(y, x) for x, y in delta.tolist()])
            r = np.sqrt(np.vecdot(delta, delta))  # np.linalg.norm(delta), row by row
            phi = start + _wrap_to_pi(phi[:, None] - start)
            longitudinal[:, cols] = direction * (phi - start) * radius
            lateral[:, cols] = direction * (radius - r[:, None])
        if len(table.frame_cols):
            # StraightLane.local_coordinates: two ddot per lane and position.
            delta = positions[:, None, :] - table.frame_start[None, :, :]
            along = np.vecdot(delta, table.frame_direction)
            across = np.vecdot(delta, table.frame_lateral)
            longitudinal[:, table.frame_cols] = along
            lateral[:, table.frame_cols] = across
            self._frame_lateral = across
        if len(table.sine_cols):
            s = longitudinal[:, table.sine_cols]
            lateral[:, table.sine_cols] -= table.sine_amplitude * np.sin(
                table.sine_pulsation * s + table.sine_phase
            )
        self.longitudinal_array = longitudinal
        self.lateral_array = lateral
        # Python floats for the scalar code (the same values, cheaper arithmetic).
        self.longitudinal = longitudinal.tolist()
        self._lateral = lateral.tolist()
        self._exact_sine_lateral: dict = {}

    # ---- exact scalar values -------------------------------------------------------------

    def lateral(self, row: int, col: int) -> float:
        """Exact lateral coordinate of position `row` on lane `col`."""
        if not self.table.is_sine[col]:
            return self._lateral[row][col]
        key = (row, col)
        value = self._exact_sine_lateral.get(key)
        if value is None:
            lane = self.table.lanes[col]
            longitudinal = self.longitudinal[row][col]
            base = float(self._frame_lateral[row, self.table.frame_of[col]])
            # SineLane.local_coordinates, on the exact straight-frame coordinates.
            value = base - lane.amplitude * float(
                np.sin(lane.pulsation * longitudinal + lane.phase)
            )
            self._exact_sine_lateral[key] = value
        return value

    def coordinates(self, row: int, col: int) -> tuple[float, float]:
        """Exactly `lanes[col].local_coordinates(positions[row])`."""
        return self.longitudinal[row][col], self.lateral(row, col)

    def distance_with_heading(self, row: int, col: int, heading: float) -> float:
        """Exactly `lanes[col].distance_with_heading(positions[row], heading)`."""
        lane = self.table.lanes[col]
        s, r = self.coordinates(row, col)
        angle = abs(utils.wrap_to_pi(heading - self.table.heading_at(col, s)))
        return abs(r) + max(s - lane.length, 0) + max(0 - s, 0) + 1.0 * angle

    # ---- closest lane ----------------------------------------------------------------------

    def closest_lanes(self, rows: list[int], headings: list[float]) -> list[int]:
        """Column of `RoadNetwork.get_closest_lane_index(position, heading)` for each row.

        All distances are computed in arrays: exactly on straight and circular lanes, within
        `ESTIMATE_TOLERANCE` on sine lanes. A lane whose lower bound exceeds the smallest
        upper bound of a row cannot be the argmin; when more than one lane survives and one of
        them is a sine lane, the survivors are scored again with the exact scalar formula and
        the first smallest wins, as `np.argmin` picks it.
        """
        table = self.table
        rows_array = np.asarray(rows, dtype=int)
        heading = np.asarray(headings, dtype=float)[:, None]
        s = self.longitudinal_array[rows_array]
        r = self.lateral_array[rows_array]
        lane_heading = np.empty_like(s)
        for _, cols, start, radius, direction in table.circle_groups:
            # CircularLane.heading_at
            lane_heading[:, cols] = direction * s[:, cols] / radius + start + np.pi / 2 * direction
        if len(table.frame_cols):
            lane_heading[:, table.frame_cols] = table.frame_heading
        if len(table.sine_cols):
            x = s[:, table.sine_cols]
            lane_heading[:, table.sine_cols] += np.arctan(
                table.sine_amplitude
                * table.sine_pulsation
                * np.cos(table.sine_pulsation * x + table.sine_phase)
            )
        angle = np.abs(_wrap_to_pi(heading - lane_heading))
        distance = (
            np.abs(r) + np.maximum(s - table.length, 0) + np.maximum(0 - s, 0) + 1.0 * angle
        )
        best = np.argmin(distance, axis=1)
        if not len(table.sine_cols):
            return best.tolist()
        slack = ESTIMATE_TOLERANCE * table.sine_mask
        upper = (distance + slack).min(axis=1)
        candidates = (distance - slack) <= upper[:, None]
        ambiguous = np.flatnonzero(
            (candidates.sum(axis=1) > 1) & (candidates & table.sine_mask).any(axis=1)
        )
        best = best.tolist()
        for k in ambiguous.tolist():
            cols = np.flatnonzero(candidates[k]).tolist()
            scores = [self.distance_with_heading(rows[k], c, headings[k]) for c in cols]
            best[k] = cols[int(np.argmin(scores))]
        return best

    # ---- lane membership (Road.neighbour_vehicles) ----------------------------------------

    def on_lane(self) -> np.ndarray:
        """`lane.on_lane(position, s, lat, margin=1)` for every position and lane, exactly."""
        table = self.table
        s = self.longitudinal_array
        lateral = np.abs(self.lateral_array)
        inside = (-table.vehicle_length <= s) & (s < table.length + table.vehicle_length)
        on = inside & (lateral <= table.on_lane_lateral)
        if len(table.sine_cols):
            # Estimated lateral coordinates: settle the near-threshold cases exactly.
            near = inside & (np.abs(lateral - table.on_lane_lateral) <= ESTIMATE_TOLERANCE)
            near &= table.sine_mask
            for row, col in zip(*np.nonzero(near)):
                on[row, col] = np.abs(self.lateral(row, col)) <= table.on_lane_lateral[col]
        return on
