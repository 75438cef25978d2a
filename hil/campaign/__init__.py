"""``robbit campaign``: the experiment series of the paper's Section V, one module a job.

- ``plan``: the controls (lists or START:STOP:COUNT), every pair in a seeded shuffle,
  DIR/plan.json
- ``state``: what became of each run (done, faulted, skipped, interrupted), saved
  atomically to DIR/state.json after every change
- ``runner``: the operator's loop over the plan (Enter run, s skip, r the last again,
  q stop), given the prompt and the run as functions (the CLI's)
- ``session``: one LabSession for the whole series (pre-flight and arm once), a run
  per plan entry in its own folder under DIR/runs/
- ``report``: every run's row (tracked speed through its Motive export, else the
  model's), campaign.csv / campaign.json, fig12.png and fig11.png
"""
