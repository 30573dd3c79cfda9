"""The `jaxupdate` command as a function: `main(argv) -> exit status` (0 done, 2 bad input, 3 numerical failure).

The command line only: the wing at the top, which wires the file readers (`jaxupdate.io`) to the workflows.
"""

from ._main import main as main
