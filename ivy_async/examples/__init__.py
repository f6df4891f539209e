"""Runnable examples that ship with ivy_async; ``python -m ivy_async demo`` runs `.demo`.

Code here is *user* code as far as ivy_async is concerned: errors, events and traces name
``file:line`` places inside these modules, as they would inside a team's robot project.
"""
