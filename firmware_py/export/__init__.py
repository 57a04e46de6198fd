"""Standard file formats for recorded signals: COMTRADE (IEEE C37.111-2013) and CSV.

:class:`~firmware_py.export.comtrade.Recording` holds sampled channels with the UTC time of
the first sample; :func:`~firmware_py.export.comtrade.write_comtrade` and
:func:`~firmware_py.export.csvfile.write_csv` write it. Sources: ``pss record`` files
(:mod:`firmware_py.export.records`), and, with the plant emulator installed, study runs and
HIL plant captures (:mod:`sim_hil.export`).
"""
