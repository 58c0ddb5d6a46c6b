"""The code generator: declares every model function once, emits C into generated/, builds it."""
