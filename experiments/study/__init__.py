"""The ablation study (L, K, embedding size): its grid, its runner, the readers of its runs, its pages, dashboards
and figures."""
