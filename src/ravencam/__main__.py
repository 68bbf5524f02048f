"""``python -m ravencam`` runs the CLI."""

from ravencam.cli import main

if __name__ == "__main__":
    main()
