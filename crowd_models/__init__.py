"""Pure-numpy crowd-navigation model cores (ORCA, social force) shared by the simulated pedestrians
(``sim.crowd``) and the baseline robot policies (``pipeline.policy``); imports only numpy."""
