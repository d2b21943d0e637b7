"""The scenario: its sections (:mod:`~diffmas.scenario.sections`), the root Struct with
the rules across fields and its loader (:mod:`~diffmas.scenario.root`), the controllers it
names (:mod:`~diffmas.scenario.controllers`), and the strict-configuration machinery that
scenarios and sweep files share (:mod:`diffmas.scenario.config`).

Pure configuration: may import :mod:`diffmas.exits` and the cores (for their parameters'
types and checks), nothing that runs.
"""
