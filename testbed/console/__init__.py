"""The web ground-station console (`tfr-hil console`, `tfr-hil run --console`).

feed.py turns the run's Zenoh samples (live) or its timeline.jsonl (replay) into view
records; actions.py checks and sends operator actions; server.py serves the page
(static/, uPlot vendored in static/vendor/uplot) on 127.0.0.1 with Starlette/uvicorn.
"""
