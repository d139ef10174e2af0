"""The formation/satellites message: a sphere per satellite and a line per tether."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
import numpy as np
from visualization_msgs.msg import Marker, MarkerArray

from .common import ORBITAL_FRAME
from ..dynamics.model import FormationModel
from ..dynamics.scaling import Scaling

_COLOURS = ((0.9, 0.2, 0.2), (0.2, 0.8, 0.2), (0.2, 0.4, 0.9))


class FormationMarkers:
    """Builds the message once; each :meth:`update` moves its points to a state.

    Parameters
    ----------
    model : FormationModel
        Where the satellites are for a state.
    scaling : Scaling
        Nondimensional lengths to metres (and the spheres' size).
    closed : bool
        Whether tether 3 exists.
    """

    def __init__(self, model: FormationModel, scaling: Scaling, closed: bool) -> None:
        self.model, self.scaling = model, scaling
        size = 0.03 * scaling.reference_length_m
        self.message = MarkerArray()
        for j in range(3):
            m = Marker(ns='satellites', id=j, type=Marker.SPHERE, action=Marker.ADD)
            m.header.frame_id = ORBITAL_FRAME
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = size
            m.color.r, m.color.g, m.color.b = _COLOURS[j]
            m.color.a = 1.0
            self.message.markers.append(m)
        lines = Marker(ns='tethers', id=0, type=Marker.LINE_LIST, action=Marker.ADD)
        lines.header.frame_id = ORBITAL_FRAME
        lines.pose.orientation.w = 1.0
        lines.scale.x = 0.2 * size
        lines.color.r = lines.color.g = lines.color.b = lines.color.a = 1.0
        pairs = ((0, 1), (1, 2), (2, 0)) if closed else ((0, 1), (1, 2))
        lines.points = [Point() for _ in range(2 * len(pairs))]
        self.message.markers.append(lines)
        # Where each satellite appears: its sphere's position, then its tether ends.
        self._points = [[m.pose.position] for m in self.message.markers[:3]]
        for k, (a, b) in enumerate(pairs):
            self._points[a].append(lines.points[2 * k])
            self._points[b].append(lines.points[2 * k + 1])

    def update(self, x: np.ndarray, t: Time,
               positions: np.ndarray | None = None) -> MarkerArray:
        """Return the message for state ``x`` (nondimensional) stamped ``t``.

        ``positions`` (3 x 3, nondimensional), where given, are the satellites' own, out
        of the plane too (the elastic world's); otherwise the model's of ``x``, in it.
        """
        if positions is None:
            r = np.zeros((3, 3))
            r[:, :2] = np.asarray(self.model.positions(x)[0])
        else:
            r = np.asarray(positions, dtype=float)
        r_m = self.scaling.to_metres(r)
        for j, points in enumerate(self._points):
            px, py, pz = (float(v) for v in r_m[j])
            for point in points:
                point.x, point.y, point.z = px, py, pz
        for m in self.message.markers:
            m.header.stamp = t
        return self.message
