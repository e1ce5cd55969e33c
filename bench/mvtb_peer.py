"""Times Corke's Machine Vision Toolbox ``IBVS.step``: the peer of ``bench/run.py --only peer``.

Run only in the peer's own venv (``machinevision-toolbox-python`` and
``roboticstoolbox-python`` bring ``opencv-python``, which would replace the project's
headless OpenCV): ``bench/run.py`` starts it as a subprocess and reads the JSON line it
prints. The servo is the toolbox's canned IBVS example (``IBVS.Example``'s arguments,
without the figure it opens): ``init()``, ``warmup`` untimed steps, then ``steps`` timed
``step(t)`` calls, started afresh from ``init()`` every ``restart`` steps so the servo
keeps working on a live error (it converges within ~100 steps).

    /work/mvtb-venv/bin/python bench/mvtb_peer.py [steps] [warmup]
"""

import json
import platform
import sys
import time
from importlib.metadata import version


def main() -> int:
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 3000
    warmup = int(sys.argv[2]) if len(sys.argv) > 2 else 200
    restart = 50

    import numpy as np
    from machinevisiontoolbox import IBVS, CentralCamera, mkgrid
    from spatialmath import SE3

    camera = CentralCamera.Default()

    def build():
        ibvs = IBVS(
            camera,
            P=mkgrid(2, 0.5, pose=SE3(-1, -1, 2)),
            pose_0=SE3(1, 1, -3) * SE3.Rz(0.6),
            pose_d=SE3(0, 0, 1),
            depth=3,
            graphics=False,
        )
        ibvs.init()
        return ibvs

    ibvs = build()
    for k in range(warmup):
        ibvs.step(k)
    perf = time.perf_counter
    out = []
    ibvs, k = build(), 0
    for i in range(steps):
        if i and i % restart == 0:
            ibvs, k = build(), 0
        t0 = perf()
        ibvs.step(k)
        out.append(perf() - t0)
        k += 1
    a = np.asarray(out) * 1e3
    print(
        json.dumps(
            {
                "median_ms": float(np.median(a)),
                "p10_ms": float(np.percentile(a, 10)),
                "p90_ms": float(np.percentile(a, 90)),
                "n": int(a.size),
                "python": platform.python_version(),
                "numpy": np.__version__,
                "versions": {
                    p: version(p)
                    for p in ("machinevision-toolbox-python", "roboticstoolbox-python", "spatialmath-python")
                },
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
