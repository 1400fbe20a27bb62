"""Training stages: ``dagger`` (imitation of the centralized expert)."""
