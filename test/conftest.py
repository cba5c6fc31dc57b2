"""Suite-wide set-up.

The signal tests send SIGINT to the processes they start. A shell starts a background job with
SIGINT ignored, and an ignored signal stays ignored across exec, so under `pytest &` (or a CI
runner that backgrounds it) those children would never see Ctrl-C. A handler of our own is reset
to the default at exec: installing Python's usual one here gives every child the default.
"""

import signal

signal.signal(signal.SIGINT, signal.default_int_handler)
