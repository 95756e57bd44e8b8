"""The mapper's ``~/cones`` view: the newest scan's model cones and laser beams as a MarkerArray."""
from __future__ import annotations

from collections.abc import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from sonar_fusion_common.readings import Kind, Readings

from ..cone_view import MAX_BEAMS_SHOWN, beam_segments, cone_outlines, newest_scan
from ..sensor_model import SonarModel


def _marker(frame: str, stamp: Time, ns: str, mid: int, kind: int, color: ColorRGBA, width: float,
            points: Sequence[Sequence[float]]) -> Marker:
    m = Marker(header=Header(frame_id=frame, stamp=stamp), ns=ns, id=mid, type=kind, action=Marker.ADD, color=color)
    m.pose.orientation.w = 1.0
    m.scale.x = width
    m.points = [Point(x=float(x), y=float(y)) for x, y in points]
    return m


def cone_markers(latest: dict[bool, Readings], model: SonarModel, frame: str, stamp: Time) -> MarkerArray:
    """LINE_STRIP per sonar cone (green echo, grey no echo) and one LINE_LIST of laser beams of the
    newest scan of each batch in ``latest`` (laser: True), replacing the previous ones."""
    markers = MarkerArray()
    for laser, readings in latest.items():
        scan = newest_scan(readings)
        ns = 'laser' if laser else 'sonar'
        markers.markers.append(Marker(header=Header(frame_id=frame, stamp=stamp), ns=ns, action=Marker.DELETEALL))
        if laser:
            segments = beam_segments(scan)
            # a viewer needs no more lines than it can draw (and building them must not stall the node)
            shown = segments[::max(1, -(-len(segments) // MAX_BEAMS_SHOWN))].reshape(-1, 2).tolist()
            markers.markers.append(_marker(frame, stamp, ns, 0, Marker.LINE_LIST,
                                           ColorRGBA(r=1.0, g=0.3, b=0.1, a=0.6), 0.01, shown))
            continue
        outlines, kinds = cone_outlines(scan, model)
        for k, (outline, kind) in enumerate(zip(outlines, kinds.tolist(), strict=True)):
            echo = kind == Kind.ECHO
            color = ColorRGBA(r=0.1 if echo else 0.6, g=0.9 if echo else 0.6, b=0.2 if echo else 0.6, a=0.9)
            markers.markers.append(_marker(frame, stamp, ns, k, Marker.LINE_STRIP, color, 0.02, outline.tolist()))
    return markers
