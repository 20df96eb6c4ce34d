"""One-process bring-ups: the nodes in one executor, for the sim (``sim``, ``fj-sim``) and
through python-can to simulated CiA 402 drives (``can``, ``fj-can``), with the lockstep runs
that compare them against the offline experiments (:mod:`fj_control.experiments`)."""
