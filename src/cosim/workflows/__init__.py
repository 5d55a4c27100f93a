"""Workflows built on the engine: parameter sweeps (:mod:`.sweep`), identification tests
(:mod:`.identify`, :mod:`.identify_out`), the discrepancy workflow on rig data (:mod:`.data`,
:mod:`.baseline`, :mod:`.signatures`, :mod:`.diagnose`, :mod:`.plots_diagnose`) and the study and
controller reports (:mod:`.report`, :mod:`.report_controllers`).
"""
