"""``python -m ev2hands.predict input=<recording> ckpt_path=<ckpt> output_dir=<dir> [camera=...]``."""

from ev2hands.predict.cli import main

if __name__ == "__main__":
    main()
