"""The rig check: cameras of one capture volume, not a calibration in other units."""

from pathlib import Path

import numpy as np
import pytest

from eetrack.geometry.cameras import Camera
from eetrack.io.frame_sources import SequenceError
from eetrack.io.plausibility import check_rig

CALIBRATION = Path("seq/calibration.toml")


def _rig(offset=(0.0, 0.0, 0.0), scale=1.0):
    """Three cameras 4 m around a subject at the origin, moved by ``offset`` and scaled."""
    eyes = np.array([(4.0, 0.0, 1.5), (0.0, 4.0, 1.5), (-3.0, -3.0, 2.0)])
    return [Camera.look_at(f"C{i}", (640, 480), 600.0, eye=scale * e + offset,
                           target=np.array([0.0, 0.0, 1.0]) * scale + offset)
            for i, e in enumerate(eyes)]


def test_a_room_sized_rig_passes_and_one_in_millimetres_does_not():
    check_rig(_rig(), CALIBRATION)  # a lab
    check_rig(_rig(offset=(100.0, 50.0, 0.0)), CALIBRATION)  # a world origin out of the room
    with pytest.raises(SequenceError, match=r"seq/calibration.toml: cameras 7,000 m apart"):
        check_rig(_rig(scale=1000.0), CALIBRATION)  # every translation in millimetres
    # a compact rig (cameras 15 cm apart) in millimetres: its size passes, its distance does not
    with pytest.raises(SequenceError, match="m apart or from the origin: the translations"):
        check_rig(_rig(offset=(5000.0, 0.0, 0.0), scale=0.04), CALIBRATION)
