"""The non-linear least-squares engine: bundle adjustment by sparse Levenberg–Marquardt with Schur elimination."""
