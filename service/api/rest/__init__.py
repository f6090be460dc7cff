"""REST adapter (FastAPI): ``celldepth.api.rest.app.create_app(engine, settings)``."""
