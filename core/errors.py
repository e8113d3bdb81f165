"""The one exception type for mistakes a user can fix (bad flags, missing or corrupt files).

The CLI turns it into a single line on stderr and exit code 2, without a traceback.
"""


class UserError(Exception):
    """A problem with the user's input; the message says what is wrong and how to fix it."""
