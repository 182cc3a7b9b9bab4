"""Theory on small finite MDPs (Lemma 1 and Lemma 2)."""
