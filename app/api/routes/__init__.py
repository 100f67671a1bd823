"""FastAPI routers (thin: parse, call a service or repository function, shape the answer)."""
