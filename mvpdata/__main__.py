"""`python -m mvpdata ...` (and `torchrun -m mvpdata ...`): the mvpdata command."""

from mvpdata.cli import main

if __name__ == "__main__":
    main()
