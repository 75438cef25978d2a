"""robbit report (being written)."""


def add_parsers(sub):
    pass
