"""The `jaxupdate` command as a function: `main(argv) -> exit status` (0 done, 2 bad input, 3 numerical failure)."""

from ._cli import main as main
