"""``python -m sb3_xdomain.zoo train|enjoy [rl-zoo3 flags]``: :func:`sb3_xdomain.zoo.cli.main`."""

from sb3_xdomain.zoo.cli import main

if __name__ == "__main__":
    main()
