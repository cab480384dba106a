"""The per-tick QP: layout, tasks and limits, assembly, solver backends and the elastic fallback."""
