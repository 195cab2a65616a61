"""Converters: recorded episodes -> conversation datasets (LLaRA's inBC / D-inBC and auxiliary sets, LiteVLP),
the answer parser that turns model text back into actions, exports to LLaRA, InternVL and VIMA layouts, and
validation.

Modules: `formats` (the set names), `geometry` (LLaRA's pixel mapping and box arithmetic), `templates` (LLaRA's
text, word for word), `episodes` (reading only the columns a format needs), `actions` (action text), `samples`
(the main formats), `auxiliary` (LLaRA's six auxiliary sets), `parse` (answers back to actions), `writer` (Parquet
shards and their Features), `convert` (the whole run, shard-parallel and resumable), `meta` (a conversion's
meta.json, read and checked), `export` and `vima_export` (other layouts), `validate`, `cli` (the `vimagen convert`
and `vimagen export` commands).
"""
