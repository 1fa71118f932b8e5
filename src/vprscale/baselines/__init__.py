"""Classical baselines: SeqSLAM (OpenSeqSLAM-exact and improved), single-image SAD, SIFT
bag-of-words."""
