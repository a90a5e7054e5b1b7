"""The accuracy report (``kfstudio eval``): kfstudio against the baselines users would pick,
on rendered ground truth, a real video with an estimator's joints, and real silhouettes."""

from .run import evaluate

__all__ = ["evaluate"]
