"""``python -m ev2hands.predict input=<recording> ckpt_path=<ckpt> output_dir=<dir> [camera=...]``."""

import sys

from ev2hands.predict.cli import input_overrides, main

if __name__ == "__main__":
    sys.argv[1:] = input_overrides(sys.argv[1:])
    main()
