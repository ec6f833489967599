"""The searches, pure ask/tell cores with no I/O: arrays of genomes out, their qualities in.

* :mod:`~prefevo.search.afpo`: Age-Fitness Pareto Optimization (section 2.1.3), the
  paper's search, with :mod:`~prefevo.search.pareto` (dominance on its objectives);
  novelty can be one more objective beside age.
* :mod:`~prefevo.search.novelty`: novelty search's archive and score (Lehman and
  Stanley 2011).
* :mod:`~prefevo.search.cmaes`: CMA-ES behind the same seam (extra ``search``).
* :mod:`~prefevo.search.nsga2`: NSGA-II (Deb et al. 2002) on several objectives with no
  age, AFPO's mutation, :mod:`~prefevo.search.pareto`'s sorting and crowding.
* :mod:`~prefevo.search.quality_diversity`: MAP-Elites, CMA-MAE and novelty search with
  local competition on pyribs (extra ``qd``), over the arena's grid of cells
  (:mod:`~prefevo.search.arena`, also the yardstick of coverage).

They know nothing of MuJoCo, the store or the web: they import only the shared
vocabulary and :mod:`prefevo.extras`, nothing of the packages above them
(tests/test_packages.py checks the order).
"""
