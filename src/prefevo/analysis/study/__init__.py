"""A study with people (``prefevo study``), read back: its participants and conditions.

* :mod:`~prefevo.analysis.study.data`: a study's participants and answers, read from a
  results store without writing.
* :mod:`~prefevo.analysis.study.agreement`: how the participants answered, against the
  paper's surrogate user on the same pairs, and against each other in a crowd.
* :mod:`~prefevo.analysis.study.results`: each participant's numbers, and each
  condition's trials as a cell of the experiment report.
* :mod:`~prefevo.analysis.study.report`: the study's report (``prefevo report
  STUDY.db``); :mod:`~prefevo.analysis.study.as_json` its numbers (``--json``).

It may import :mod:`prefevo.analysis.report` (a condition is a cell of the experiment
report, written with the same document and tables), what runs trials
(:mod:`prefevo.run`) and what is below it; not :mod:`prefevo.web` (it reads what the
study's server stored, through the store), nor :mod:`prefevo.cli`.
"""
