"""The names of the conversation sets, written once: what `--format` takes and what each sample's `set` says.

A main set is one of LLaRA's (`d-inbc`, `inbc`) or LiteVLP's (`litevlp-s`, `litevlp-m`); the auxiliary sets are
named in auxiliary.py and the retry sets in retries.py. This module imports nothing, so the benchmarks, the
evaluation and the trainer can name a set without loading the converters.
"""

D_INBC = "d-inbc"  # LLaRA's D-inBC: the prompt's objects and the observation as text boxes
INBC = "inbc"  # LLaRA's inBC: the prompt's images as images
LITEVLP_S = "litevlp-s"  # LiteVLP, one observation
LITEVLP_M = "litevlp-m"  # LiteVLP, the history of observations as images
SINGLE_IMAGE_FORMATS = (D_INBC, INBC, LITEVLP_S)  # one image a request: the current observation
MAIN_FORMATS = (*SINGLE_IMAGE_FORMATS, LITEVLP_M)
IMAGE_ORDERS = ("collection", "interleaved")  # litevlp-m: image tokens first, or each in its place
ANSWER_MODES = ("multi", "single")  # every remaining action (LLaRA's default), or the next one
