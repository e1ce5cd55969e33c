"""The simulated world, the only code that holds the ground truth.

``camera`` (pinhole cameras and the stereo rig), ``lens`` (radial distortion), ``robot``
(the arm through Pinocchio), ``paths`` (the line with finite reversals), ``plant`` (the
drives, the delay queue, lost frames), ``world`` (arm, rig, marks, target paths: the truth),
``markers`` (the scene's objects), ``textures`` (their textures), ``homography`` (where they
land in an image), ``noise`` (the sensor noise bank), ``render`` (the renderer),
``sensors`` (geometric and rendered vision), ``scenario`` (what a seed varies of the scene),
``kinematic`` (all of it behind :class:`avs_viz.interface.World`), ``mujoco`` (the second
world, MuJoCo's). The run loop's one door in is :func:`avs_viz.worlds.make_world`.
"""
