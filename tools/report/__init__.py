"""``bench report``: the studies, figures and page that compare the bench with Attia et al. 2018.

Modules: :mod:`~tools.report.studies` (independent, picklable study runs),
:mod:`~tools.report.plan` (which studies a quick or full report runs),
:mod:`~tools.report.executor` (parallel execution with a progress bar),
:mod:`~tools.report.tables` (tables from study results), :mod:`~tools.report.figures`
(matplotlib figures) and :mod:`~tools.report.page` (HTML and Markdown writer).
"""
