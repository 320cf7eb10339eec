"""The operator app's routes, one module per resource.

Each module has one ``register_<resource>_routes(app, ...)`` that adds its routes
to the app; :func:`apprentice.server.app.create_app` calls them in turn.
"""
