"""``python -m ev2hands.generate size=tiny output_dir=DIR seed=0``."""

from ev2hands.generate.cli import main

if __name__ == "__main__":
    main()
