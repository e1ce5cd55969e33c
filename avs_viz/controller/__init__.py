"""The controller: sees pixels, joint values and time, nothing of the world's truth.

``stereo`` (uncalibrated rectification, Sec. 2.3), ``vstif`` (the transition models and
the split of the image motion, eqs. 14-27), ``landmarks`` (which landmarks serve as
stationary references, Sec. 6), ``jacobian`` (online image Jacobian estimation, eq. 6),
``target_motion`` (the target's image velocity for the feed-forward), ``predictor`` (the
identified drive), ``law`` (the control law, eq. 29, and the damped pseudo-inverse),
``exploration`` (the initial Jacobian), ``guard`` (the joint limits), ``modes`` (conventional,
extended and dynamic-Broyden, one file each), ``control`` (the controller that puts them
together), ``status`` (what it shows); ``dynamic_broyden`` (the landmark-free rival
estimator); ``checks`` (a shared helper). Imports numpy, scipy, OpenCV and the package's
``interface``, ``config`` and ``errors`` only.
"""
