"""The road and road network of the fast simulation.

`FastRoadNetwork` answers `get_closest_lane_index` from a `LaneTable`; `FastRoad` keeps a
`LaneView` of the current vehicle positions and uses it for the neighbour search, the
vehicles' lane coordinates, the closest-lane update after each step and the collision pre-check.

Why the order of operations is unchanged:

* Vehicles decide (`act`) from positions that no decision moves, so one view serves all the
  decisions of a tick. It is rebuilt whenever the list of vehicles or any position differs
  from the one it was computed for.
* A vehicle's step reads nothing of the others, and the closest lane is read by nobody
  before the step of the whole road ends. The fast vehicles therefore leave their lane
  update to the road, which computes every closest lane at once after all steps, before the
  collisions, exactly where highway-env would have them ready.
* Collisions are checked pair by pair in highway-env's order, with highway-env's own method;
  the pairs skipped are those for which it surely does nothing (`collisions`).
"""

from __future__ import annotations

import numpy as np
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.objects import Landmark

from drlurban.sim.fast_collisions import clearly_apart, close_pairs, is_plain_rectangle
from drlurban.sim.fast_lanes import LaneTable, LaneView


class FastRoadNetwork(RoadNetwork):
    """A `RoadNetwork` whose closest-lane lookup scores all lanes with a few array operations.

    The lane table is built on first use and rebuilt when `graph` is replaced or a lane is
    added through `add_lane`; the network must not be edited in place after that.
    """

    def __init__(self) -> None:
        super().__init__()
        self._table: LaneTable | None = None

    def add_lane(self, _from, _to, lane) -> None:
        self._table = None
        super().add_lane(_from, _to, lane)

    @property
    def table(self) -> LaneTable:
        table = self._table
        if table is None or table.graph is not self.graph:
            table = self._table = LaneTable(self.graph)
        return table

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None):
        table = self.table
        if heading is None or not table.supported:
            return super().get_closest_lane_index(position, heading)
        view = LaneView(table, np.array(position, dtype=float).reshape(1, 2))
        return table.indexes[view.closest_lanes([0], [heading])[0]]


class FastRoad(Road):
    """A `Road` that shares one `LaneView` of the vehicles between all queries of a tick."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._view: _RoadView | None = None
        self._frozen: _RoadView | None = None
        self.deferred_lane_updates: list | None = None

    def __getstate__(self) -> dict:
        # Views index vehicles by identity: a copy of the road starts without any.
        state = self.__dict__.copy()
        state.update(_view=None, _frozen=None, deferred_lane_updates=None)
        return state

    # ---- the view of the current positions ----------------------------------------------

    @property
    def fast(self) -> bool:
        """Whether the fast paths apply (a FastRoadNetwork whose lanes are all supported)."""
        network = self.network
        return isinstance(network, FastRoadNetwork) and network.table.supported

    def current_view(self) -> _RoadView:
        """The view of the road as it is now, reused when nothing has moved."""
        if self._frozen is not None:
            return self._frozen
        items = self.vehicles + self.objects
        view = self._view
        if view is None or not view.describes(items):
            view = self._view = _RoadView(self.network.table, items)
        return view

    def freeze(self) -> _RoadView | None:
        """Pin the current view while vehicles decide; returns the previous pin."""
        previous = self._frozen
        if previous is None:
            self._frozen = self.current_view()
        return previous

    def unfreeze(self, previous) -> None:
        self._frozen = previous

    def view_of(self, obj) -> tuple[_RoadView, int] | tuple[None, None]:
        """The pinned view and the row of `obj` in it, when decisions are being taken."""
        view = self._frozen
        if view is not None:
            row = view.row_of.get(id(obj))
            if row is not None and view.items[row] is obj:
                return view, row
        return None, None

    def longitudinal(self, lane, obj) -> float:
        """`lane.local_coordinates(obj.position)[0]`."""
        view, row = self.view_of(obj)
        if view is not None:
            col = view.table.column_of.get(id(lane))
            if col is not None:
                return view.lanes.longitudinal[row][col]
        return lane.local_coordinates(obj.position)[0]

    def lane_distance(self, lane, obj, other) -> float:
        """`lane.local_coordinates(other.position)[0] - lane.local_coordinates(obj.position)[0]`."""
        view = self._frozen
        if view is not None:
            row_of, items = view.row_of, view.items
            row, other_row = row_of.get(id(obj)), row_of.get(id(other))
            col = view.table.column_of.get(id(lane))
            if (
                row is not None
                and other_row is not None
                and col is not None
                and items[row] is obj
                and items[other_row] is other
            ):
                longitudinal = view.lanes.longitudinal
                return longitudinal[other_row][col] - longitudinal[row][col]
        return lane.local_coordinates(other.position)[0] - lane.local_coordinates(obj.position)[0]

    # ---- highway-env's Road interface -------------------------------------------------------

    def act(self) -> None:
        if not self.fast:
            return super().act()
        previous = self.freeze()
        try:
            for vehicle in self.vehicles:
                vehicle.act()
        finally:
            self.unfreeze(previous)

    def step(self, dt: float) -> None:
        if not self.fast or self.record_history:
            return super().step(dt)
        self.deferred_lane_updates = pending = []
        try:
            for vehicle in self.vehicles:
                vehicle.step(dt)
        finally:
            self.deferred_lane_updates = None
        view = self._view = _RoadView(self.network.table, self.vehicles + self.objects)
        if pending:
            rows = [view.row_of[id(v)] for v in pending]
            cols = view.lanes.closest_lanes(rows, [v.heading for v in pending])
            table = view.table
            for vehicle, col in zip(pending, cols):
                vehicle.lane_index = table.indexes[col]
                vehicle.lane = table.lanes[col]
        self._handle_collisions(view, dt)

    def _handle_collisions(self, view: _RoadView, dt: float) -> None:
        """`Road.step`'s collision loop, on the pairs for which it can do something.

        See `drlurban.sim.fast_collisions` for why the pairs left out are exactly those for
        which highway-env's `handle_collisions` does nothing.
        """
        vehicles = self.vehicles
        if len(vehicles) > 1:
            diagonals = np.array([v.diagonal for v in vehicles], dtype=float)
            speeds = np.array([v.speed for v in vehicles], dtype=float)
            positions = view.positions[: len(vehicles)]
            for i, j in close_pairs(positions, diagonals, speeds, dt):
                vehicle, other = vehicles[i], vehicles[j]
                if is_plain_rectangle(vehicle) and is_plain_rectangle(other):
                    if clearly_apart(vehicle, other, dt):
                        continue
                vehicle.handle_collisions(other, dt)
        if self.objects:
            for vehicle in vehicles:
                for other in self.objects:
                    vehicle.handle_collisions(other, dt)

    def neighbour_vehicles(self, vehicle, lane_index=None):
        """`Road.neighbour_vehicles`, reading the lane coordinates from the view.

        The candidates are visited in highway-env's order (vehicles, then objects) and each
        on the first searched lane it is on, so the ties between equal longitudinal positions
        resolve as they do there (last one for the front vehicle, first one for the rear).
        """
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        if not isinstance(lane_index, tuple) or not self.fast:
            return super().neighbour_vehicles(vehicle, lane_index)
        view = self.current_view()
        table = view.table
        lane = self.network.get_lane(lane_index)
        row = view.row_of.get(id(vehicle))
        if row is not None and view.items[row] is vehicle:
            s = view.lanes.longitudinal[row][table.column_of[id(lane)]]
        else:
            s = lane.local_coordinates(vehicle.position)[0]
        search = table.search_lanes(lane_index, self.neighbour_vehicles_connected_lanes)
        found: dict[int, float] = {}
        occupants = view.occupants
        for col, offset in search:
            for other, s_other in occupants[col]:
                if other not in found:
                    found[other] = s_other + offset
        s_front = s_rear = None
        v_front = v_rear = None
        items = view.items
        for other in sorted(found):
            v = items[other]
            if v is vehicle or view.landmark[other]:
                continue
            s_v = found[other]
            if s <= s_v and (s_front is None or s_v <= s_front):
                s_front = s_v
                v_front = v
            if s_v < s and (s_rear is None or s_v > s_rear):
                s_rear = s_v
                v_rear = v
        return v_front, v_rear


class _RoadView:
    """Positions of the road's vehicles and objects at one instant, on every lane."""

    def __init__(self, table: LaneTable, items: list) -> None:
        self.table = table
        self.items = items
        self.positions = (
            np.array([obj.position for obj in items], dtype=float).reshape(-1, 2)
        )
        self.row_of = {id(obj): row for row, obj in enumerate(items)}
        self.landmark = [isinstance(obj, Landmark) for obj in items]
        self.lanes = LaneView(table, self.positions)
        self._occupants = None

    def describes(self, items: list) -> bool:
        """Whether this view is still exact for `items` at their current positions."""
        mine = self.items
        if len(mine) != len(items):
            return False
        for a, b in zip(mine, items):
            if a is not b:
                return False
        positions = np.array([obj.position for obj in items], dtype=float).reshape(-1, 2)
        return positions.tobytes() == self.positions.tobytes()  # bitwise: -0.0 is not 0.0

    @property
    def occupants(self) -> list[list[tuple[int, float]]]:
        """For each lane column, the (row, longitudinal) of the items on it (margin 1 m)."""
        if self._occupants is None:
            on = self.lanes.on_lane()
            longitudinal = self.lanes.longitudinal
            occupants = [[] for _ in self.table.lanes]
            cols, rows = np.nonzero(on.T)  # by lane, then in the order of the items
            for col, row in zip(cols.tolist(), rows.tolist()):
                occupants[col].append((row, longitudinal[row][col]))
            self._occupants = occupants
        return self._occupants
