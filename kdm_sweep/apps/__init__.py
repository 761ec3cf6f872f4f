"""What users run: the command line (:mod:`.cli`), the Propositions checked against the
numbers (:mod:`.validate`), the passive-selection finder (:mod:`.finder`), the benchmark
(:mod:`.bench`), the paper's experiments (:mod:`.simulate`) and the atlas extras
(:mod:`.extras`)."""
