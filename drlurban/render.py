"""A north-up picture of the whole roundabout, for people (not for the agent).

Road gray, route blue, other vehicles green, the ego red, the goal a white ring.
"""

from __future__ import annotations

import cv2
import numpy as np

VIEW = 60.0  # half-width of the picture [m]
PIXELS_PER_METRE = 5.0
ROAD = (90, 90, 90)
ROUTE = (40, 90, 230)
OTHER = (40, 200, 60)
EGO = (230, 40, 40)


def render_scene(env, view: float = VIEW, ppm: float = PIXELS_PER_METRE) -> np.ndarray:
    """RGB uint8 image (H x W x 3) of the env's current scene, x east, y south."""
    size = int(round(2 * view * ppm))
    roadmap = env.roadmap
    # The map, cropped from the world raster and scaled to the picture.
    lo = np.floor(roadmap.to_pixels((-view, -view))).astype(int)
    hi = np.ceil(roadmap.to_pixels((view, view))).astype(int)
    crop = roadmap.mask[lo[1] : hi[1], lo[0] : hi[0]]
    gray = cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA)
    image = np.zeros((size, size, 3), dtype=np.uint8)
    image[gray > 127] = ROAD

    def px(points):
        return np.round((np.asarray(points) + view) * ppm * 16).astype(np.int32)

    cv2.polylines(image, [px(env.route.points)], False, ROUTE, thickness=max(1, int(ppm)), lineType=cv2.LINE_AA, shift=4)
    goal = px(env.route.checkpoint_positions[-1])
    cv2.circle(image, tuple(int(v) for v in goal), int(2 * ppm * 16), (255, 255, 255), 2, cv2.LINE_AA, shift=4)
    for vehicle in env.road.vehicles:
        colour = EGO if vehicle is env.ego else OTHER
        cv2.fillPoly(image, [px(vehicle.polygon()[:4])], colour, lineType=cv2.LINE_AA, shift=4)
    return image
