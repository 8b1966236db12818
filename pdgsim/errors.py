"""The two kinds of failure the CLI distinguishes (DESIGN.md exit codes).

``BadInput`` (exit 2): something the user gave us is wrong; the message is one line naming the
file, the key and the reason. ``JobFailed`` (exit 1): the input was fine but the job did not
succeed (no convergence, crash landing); the message says why.
"""


class BadInput(ValueError):
    """Bad user input: exit code 2, one line, no traceback."""


class JobFailed(RuntimeError):
    """The job ran but failed: exit code 1 with the reason."""
