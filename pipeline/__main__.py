"""``python -m pipeline`` runs the ``arter`` command line."""

from pipeline.cli import main

if __name__ == "__main__":
    main()
