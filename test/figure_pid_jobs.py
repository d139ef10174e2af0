"""Jobs for the figure helper's tests: each leaves the id of the process that ran it."""

import os


def write_pid(path: str) -> str:
    """Write this process's id to ``path``."""
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(str(os.getpid()))
    return path


def exit_now(status: int) -> None:
    """End this process at once, as a crash would."""
    os._exit(status)
