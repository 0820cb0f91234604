"""The quality-assurance programme of the positioning system (docs/QA.md).

Daily, monthly and annual tests (AAPM TG-142, TG-147, TG-302, MPPG 9.a) run against the room of a
:class:`~spg.workflow.context.WorkflowContext` and the capabilities of a
:class:`~spg.workflow.qa.environment.QAEnvironment` (the simulated room's phantom with known
truth, its relay witness and its stepped chair clock; a configured room offers what it has).
One module per test family: :mod:`~spg.workflow.qa.daily`, :mod:`~spg.workflow.qa.monthly`,
:mod:`~spg.workflow.qa.annual`; :mod:`~spg.workflow.qa.runner` runs and records them, and
:mod:`spg.workflow.qa_gate` shows and enforces a failed daily QA (outside this package, so that
the stages import it without a cycle).

This package's ``__init__`` imports nothing.
"""
