"""The paper's Laikago experiment: curriculum over box heights 0 -> 0.40 m, then direct CMA-ES.

Examples:
  python -m experiments.laikago_jump                      # preset fast, results in runs/
  python -m experiments.laikago_jump --preset quick       # about 3 minutes on a 2-core CPU
  python -m experiments.laikago_jump --preset paper --out runs/paper
  python -m experiments.laikago_jump --out runs/paper --resume

Writes config.json, metrics.json, best_knots.npz, curves.png and a GIF and a
filmstrip PNG for the curriculum's last solved stage and the baseline (docs/outputs.md).
"""

import sys

from experiments._cli import main

if __name__ == "__main__":
    sys.exit(main("laikago_jump", __doc__))
