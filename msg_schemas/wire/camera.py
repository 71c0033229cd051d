"""The camera topics of a view (the contract names them per view: ``/camera/<view>/...``)."""
from __future__ import annotations


def image_topic(view: str) -> str:
    """``sensor_msgs/Image`` of ``view``."""
    return f"/camera/{view}/image_raw"


def info_topic(view: str) -> str:
    """``sensor_msgs/CameraInfo`` of ``view``."""
    return f"/camera/{view}/camera_info"
