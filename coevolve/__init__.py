"""coevolve: body and brain co-evolution with OpenAI-ES on PyBullet locomotors."""

__version__ = "0.1.0"
