#!/usr/bin/env python3
"""avs-viz entry point: `python app.py` starts the live demo; `--headless` and `--sweep` run without a browser."""

import sys

from avs_viz.cli import main

if __name__ == "__main__":
    sys.exit(main())
