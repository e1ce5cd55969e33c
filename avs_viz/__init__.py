"""avs-viz: adaptive binocular visual servoing for tracking an unknown moving object.

The numerical core (``stereo``, ``vstif``, ``jacobian``, ``control``) imports numpy and
OpenCV only. The simulated world (``world``, ``camera``, ``render``) is the only code that
knows the ground truth. ``viz`` (viser) is imported by the demo alone.
"""

__version__ = "0.1.0"
