"""The ego's sensors: a front pinhole camera (``camera``) and a heading-aligned bird's-eye view (``bev``).

Both draw one RGB frame from the static :class:`~mtlfd.sim.state.MapRaster` and a
:class:`~mtlfd.sim.state.WorldSnapshot`, with OpenCV only (no GL, no pygame), so that thousands of
frames per minute can be recorded on a CPU. Built by name from the ``SENSORS`` registry::

    camera = SENSORS.build({"type": "front_camera", "width": 320, "height": 180})
    rgb = camera.render(raster, snapshot)  # (180, 320, 3) uint8

Frame: highway-env world metres, x right, y down, heading = atan2(dy, dx); the driver's right is
``(-sin h, cos h)``. Heights (z) are metres above the ground. Images are RGB, row 0 at the top.

What the camera draws: the ground from the raster's classes (:data:`CLASS_COLOURS`); each vehicle as
a body plus a glass cabin (:data:`VEHICLE_PARTS`), each pedestrian as legs, torso and head
(:data:`PEDESTRIAN_PARTS`), all scaled to the agent's length, width and height; each traffic light
as a pole with a head whose lamps (red, yellow, green from the top; only the current state lit)
sit on the face that points along ``TrafficLights.heading`` -- i.e. the heading is the direction
the signal faces, towards the traffic it controls (the controlled lane's heading + pi).

Modules: :mod:`~mtlfd.sim.sensors.common` (colours, geometry), :mod:`~mtlfd.sim.sensors.camera`
(:class:`FrontCamera`), :mod:`~mtlfd.sim.sensors.bev` (:class:`BirdsEyeView`). A sensor plugin is one
more ``SENSORS`` entry with ``shape`` and ``render(raster, snapshot)`` (docs/plugins.md).
"""

from mtlfd.sim.sensors.bev import BirdsEyeView
from mtlfd.sim.sensors.camera import PEDESTRIAN_PARTS, VEHICLE_PARTS, FrontCamera
from mtlfd.sim.sensors.common import CLASS_COLOURS, DIM_LAMP, EGO_COLOUR, LAMP_COLOURS, coloured_raster

__all__ = [
    "CLASS_COLOURS",
    "DIM_LAMP",
    "EGO_COLOUR",
    "LAMP_COLOURS",
    "PEDESTRIAN_PARTS",
    "VEHICLE_PARTS",
    "BirdsEyeView",
    "FrontCamera",
    "coloured_raster",
]
