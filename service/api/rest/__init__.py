"""REST adapter (FastAPI): ``service.api.rest.app.create_app(engine, settings)``."""
