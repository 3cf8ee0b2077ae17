"""Running a scenario: one run description, executed in one process or over Zenoh.

:func:`~flatfloor.running.description.describe` makes the
:class:`~flatfloor.running.description.RunDescription` of a run once from the config;
:func:`~flatfloor.running.execute.execute` hands it to the runtime the config names;
:mod:`flatfloor.running.record` writes a run's output folder as it goes.
"""
