# Configuration, validated once against workflow/schemas/config.schema.yaml before any job runs,
# with the sheets and every user-given profile file. The helpers live in stepedge.pipeline.workflow, where
# they are unit-tested. The scheduling process (not a job re-reading the workflow on a cluster node)
# also checks the dictionary store and has one that fails its integrity check assembled again.
from stepedge.pipeline.workflow import code_version, plan_or_exit

PLAN = plan_or_exit(
    config,
    main=not (workflow.remote_exec or workflow.subprocess_exec),
    local=workflow.local_exec,
)


wildcard_constraints:
    shard=r"\d{5}",
