"""Ways to fit a pm_birl model besides ``pm.sample``: PolicyWalk, MAP, ADVI, AVRIL and the
iterative trajectory-sample fit, behind one entry point."""
