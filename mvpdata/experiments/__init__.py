"""The experiment machinery over the stages: pipeline files and their variants (pipeline),
declared studies and their records (study), statistics at the seed level (stats), the results
page and figures made from records (report)."""
