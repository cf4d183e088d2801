"""The project's user-facing error: the CLI prints its message on one line and exits with code 2."""


class StereocalibError(Exception):
    """A problem with the user's input (file, folder, option) that the message explains and says how to fix."""
