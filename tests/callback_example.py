"""Callbacks for tests/unit/test_callbacks.py, by import path as `observe.callbacks` names them."""

SEEN: list = []


class Recording:
    """Keeps what each hook saw (docs/architecture.md's example does the same with a print)."""

    def on_e_step(self, record):
        SEEN.append(("e", record.iteration, record.env_steps, record.assigned_returns(), tuple(record.assignment)))

    def on_m_step(self, record):
        SEEN.append(("m", record.iteration, record.env_steps, sum(r.env_steps for r in record.results)))

    def on_run_end(self, summary):
        SEEN.append(("end", summary["iterations"], summary["held_out_mean"]))


class Failing:
    def on_m_step(self, record):
        raise ValueError("no room for the report")


class Nothing:
    pass
