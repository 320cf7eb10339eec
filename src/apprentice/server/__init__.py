"""The operator web app: the digital twin in the browser, teaching and approving.

``apprentice.server.app.create_app`` builds the FastAPI app (needs the
``server`` extra); :func:`apprentice.server.run.serve` runs it for ``apprentice
serve``. Importing this package needs neither FastAPI nor uvicorn.
"""
