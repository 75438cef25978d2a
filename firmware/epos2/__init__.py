"""Maxon EPOS2 over CANopen: a MicroPython-subset master for one drive.

Modules: ``cob`` (COB-IDs), ``nmt``, ``sdo`` (expedited client), ``pdo`` (mapping and
PDO codecs), ``cia402`` (drive state machine), ``emcy`` (fault codes and names),
``heartbeat`` (consumer), ``startup`` (commissioning, ``StartUp``), ``client``
(``Epos2Client`` tying them together).
The EDS of the objects used is ``epos2.eds`` beside this file.
"""
