"""Exit statuses of the command line (documented in ``robbit --help`` and the README)."""

EXIT_OK = 0
EXIT_USAGE = 2  # usage or configuration refused
EXIT_DEVICE = 3  # a device could not be opened
EXIT_PREFLIGHT = 4  # pre-flight refused the start-up (or a link faulted while waiting to arm)
EXIT_NOT_ARMED = 5
EXIT_FAULT = 6  # the run ended in a fault
EXIT_INTERRUPTED = 130  # Ctrl-C, SIGTERM

EXIT_CODES_TEXT = ("exit status: 0 done, 2 usage or configuration refused, 3 device not opened, "
                   "4 pre-flight refused the start-up, 5 not armed, 6 the run ended in a fault, "
                   "130 interrupted")
