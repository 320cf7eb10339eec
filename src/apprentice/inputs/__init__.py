"""Reading and checking what a user hands in, before anything is written.

:mod:`.text` decodes text files (UTF-8, with the line and column of a bad byte) and
describes YAML/JSON parse errors in one phrase; :mod:`.checks` checks the paths a command
will write (KB, log, output). Whether a site's poses are within reach is the site's own
check (:func:`apprentice.site.reach.check_sites_runnable`).
"""
