"""The one error type for bad user input: the command line prints its message on one line and exits 2."""


class UserError(ValueError):
    """Bad input from a user (a file, a flag, a setting). The message names the problem.

    It is kept to one line of at most ``MAX_CHARS`` characters whatever the input it quotes: line
    breaks become spaces, and the middle of a longer message (a quoted value) gives way to "...".
    """

    MAX_CHARS = 600

    def __init__(self, message: object = "") -> None:
        text = " ".join(str(message).split("\n"))
        if len(text) > self.MAX_CHARS:
            half = self.MAX_CHARS // 2 - 3
            text = f"{text[:half]} ... {text[-half:]}"
        super().__init__(text)
