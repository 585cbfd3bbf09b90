"""Station processes, the real-time loop, the Zenoh link with delay emulation, and the CLI."""


def version() -> str:
    """The installed package's version (or "unknown" when run from an uninstalled tree)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("bilateral-teleop")
    except PackageNotFoundError:
        return "unknown"
