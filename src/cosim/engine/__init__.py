"""The engine: scenarios as typed records (:mod:`.scenario`, checked by :mod:`.validate` before t=0),
FMU access (:mod:`.fmu`), units (:mod:`.units`), the fixed-step master (:mod:`.master`, its generated
stepping loop :mod:`.kernel`, signal handling :mod:`.interrupt`), results and their files
(:mod:`.results`, :mod:`.output`), metrics and expectations (:mod:`.metrics`, :mod:`.expectations`)
and SSP exchange (:mod:`.ssp`). Nothing here imports :mod:`cosim.workflows`.
"""
