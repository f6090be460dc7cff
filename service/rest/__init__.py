"""REST adapter (FastAPI): ``service.rest.app.create_app(engine, settings)``."""
