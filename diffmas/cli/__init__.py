"""The command line: one parser (:mod:`diffmas.cli.main`), one module per verb, and the
pattern every verb follows (:mod:`diffmas.cli.verbs`: shared arguments, bad input turned
into exit 2).

A verb module adds its arguments and a ``main(args)`` returning :class:`diffmas.exits.Exit`;
it imports what it runs only once its arguments are parsed. The warm run server that the
sweep's workers drive (:mod:`diffmas.cli.server`) lives here too: it runs verbs. This room
is the top: it may import every other room and core; nothing imports it but
``diffmas.__main__``.
"""
