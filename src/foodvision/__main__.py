"""``python -m foodvision`` runs the command-line interface."""

from foodvision.cli import main

if __name__ == "__main__":  # pragma: no cover
    main()
