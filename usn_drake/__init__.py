"""Grasping unknown objects under shape uncertainty on Drake (USN, MC-dropout, Barrett, Panda).

Importing the package changes nothing in the process; the ``usn-drake`` command sets its
process-wide switches in ``cli.main`` (``process_settings``), and a script can do the same with
``usn_drake.process_settings.apply_process_settings()``.
"""
