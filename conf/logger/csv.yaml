# metrics.csv and summary.json in the run folder; needs no account.
name: csv
