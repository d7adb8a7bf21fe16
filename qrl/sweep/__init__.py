"""The paper's protocol as a job grid, run on this machine or on a Ray cluster."""

from qrl.sweep.local import JobResult, execute_job, run_local, summary_table, template_command
from qrl.sweep.plan import PROTOCOLS, Job, format_plan, make_plan, plan_summary

__all__ = [
    "PROTOCOLS",
    "Job",
    "JobResult",
    "execute_job",
    "format_plan",
    "make_plan",
    "plan_summary",
    "run_local",
    "summary_table",
    "template_command",
]
