"""Example controllers for ``agents.controller = "examples.controllers.<module>:<callable>"``
(docs/controllers.md): each module holds one, unlike the built-in CVT law in kind."""
