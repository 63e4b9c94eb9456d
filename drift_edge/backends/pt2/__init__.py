"""AOTInductor packages (``.pt2``): ``runtime`` (the loader, torch only) and ``session``."""
