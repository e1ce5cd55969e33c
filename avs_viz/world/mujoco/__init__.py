"""The second world: the project's scene in MuJoCo, a simulator no one here wrote.

The arm is compiled by MuJoCo from example-robot-data's URDF and driven through velocity
loops under its own rigid-body dynamics; the stereo rig is two MuJoCo cameras on the flange;
MuJoCo's renderer makes the images the tracker sees; poses, projections and the image
Jacobian (the truth the metrics use) come from MuJoCo's kinematics. The layout (marks, start
posture, target path) is taken from the kinematic :class:`~avs_viz.world.world.World` of the
same seed, so one seed gives one scene in both worlds (``docs/mujoco.md``).

Importing this package does not import MuJoCo: it only picks the offscreen GL backend
(:func:`~avs_viz.world.mujoco.gl.use_offscreen_gl`, which must run before ``import mujoco``);
the modules below import it. Entry points: :class:`~avs_viz.world.mujoco.world.MujocoWorld`
and :class:`~avs_viz.world.mujoco.vision.MujocoRenderVision`.
"""

from .gl import use_offscreen_gl

use_offscreen_gl()
