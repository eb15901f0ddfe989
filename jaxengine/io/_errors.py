"""The one error the file layer raises: a one-line message naming the file and what to do."""


class DatasetError(ValueError):
    """A file that is not a readable jaxengine dataset, or a write that would lose data.

    The message is one line that names the file, says what is wrong and how to fix it; the CLI
    prints it as it is and exits non-zero.
    """
