"""`pentabot sweep`: many training runs (seeds x hyperparameters x randomization ranges) on Ray.

config.py reads and checks a sweep file and expands it into trials; stopping.py holds the early
stopping rules; trial.py trains and benches one trial (the same `train()` as `pentabot train`);
runner.py schedules the trials on Ray with resume; table.py turns the trials into the table and
figure (mean and 95 % t-interval over seeds).
"""
