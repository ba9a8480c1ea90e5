"""experiments.determinism: copies of the same runs in one program, compared row by row."""

from cmc_jax import config as C
from experiments import determinism as D
from experiments import sensitivity as S


def test_copies_of_the_same_runs_are_the_same_rows_on_the_cpu_and_a_changed_row_is_found(
    tmp_path,
):
    cfg = C.tiny(S.base_config("authors", "reach", 4))
    cfg = C.replace(cfg, train={"episodes": 4, "seeds": 2, "episodes_per_chunk": 1})
    result = D.measure(cfg, str(tmp_path), copies=(0.1, 10.0))
    assert result["identical"] and result["runs"] == 4 and result["episodes"] == 4
    assert [s["first_difference"] for s in result["seeds"]] == [None, None]
    assert result["device"] == "cpu" and result["s_per_episode"] > 0
    # first_difference: the first episode of that seed whose compared columns differ.
    rows = [
        {"episode": e, "seed": s, **{k: "0" for k in D.COMPARED}} for e in (1, 2, 3) for s in (0, 1)
    ]
    changed = [dict(r) for r in rows]
    changed[5]["success"] = "1"  # episode 3, seed 1
    assert D.first_difference(rows, changed, 1) == 3
    assert D.first_difference(rows, changed, 0) is None
