"""The operator console: SPG in a browser (``spg console``; docs/CONSOLE.md).

A FastAPI application (:mod:`spg.console.app`) serves plain HTML, CSS and ES-module JavaScript
from :mod:`spg.console` 's ``static`` folder and a documented HTTP API (``/docs``) that calls
the same workflow functions as the command line (:mod:`spg.console.service`).  Live camera
views and the monitoring state reach the browser over one WebSocket from latest-value slots
(:mod:`spg.console.live`): the monitoring loop publishes into a slot and never waits for a
browser.  Users, roles and logins (:mod:`spg.console.users`) live in the record store, and
every action is audited with the user who did it.
"""
