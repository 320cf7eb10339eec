"""`apprentice reproduce`: the paper's case studies and wooden frame, ours beside theirs.

:mod:`.studies` runs them and formats the table; :mod:`.plotting` draws the Fig. 21/22
style charts (matplotlib, imported only when ``--plot`` asks for it).
"""

from apprentice.reproduce.studies import examples_dir, format_report, load_inputs, reproduce

__all__ = ["examples_dir", "format_report", "load_inputs", "reproduce"]
