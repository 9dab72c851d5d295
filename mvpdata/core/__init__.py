"""Infrastructure every stage stands on, and no maths: files written atomically and through no
link (files), a stage's output folder and its inputs' checks (outputs), manifests and their
verification (manifest), parallel units with a resumable ledger (parallel), model files
(checkpoint), seeds and devices (runtime)."""
