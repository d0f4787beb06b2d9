"""``python -m ev2hands.predict input=<recording> output_dir=<dir> [ckpt_path=<ckpt>] [camera=...]``
(no ``ckpt_path``: the shipped pretrained model)."""

import sys

from ev2hands.predict.cli import input_overrides, main

if __name__ == "__main__":
    sys.argv[1:] = input_overrides(sys.argv[1:])
    main()
