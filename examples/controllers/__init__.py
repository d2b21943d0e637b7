"""Example controllers for ``agents.controller = "examples.controllers.<module>:<callable>"``
(docs/controllers.md), each module holding one: ``gradient`` and ``hold`` unlike the
built-in CVT law in kind, ``near_boost`` the built-in law with one step changed
(:class:`diffmas.controllers.Cvt` subclassed)."""
