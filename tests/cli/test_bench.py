"""`dlsm bench`: one JSON object with every kernel path's throughput."""


def test_cli_bench_prints_one_json_object(capsys):
    import json

    from dlsm_plugin.cli import main

    assert (
        main(
            [
                "bench",
                "--particles",
                "1000",
                "--path",
                "all",
                "--threads",
                "1",
                "--repeats",
                "2",
                "--no-compile",
                "--json",
            ]
        )
        == 0
    )
    res = json.loads(capsys.readouterr().out)
    assert res["path"] == "csr" and res["threads"] == [1] and res["n_particles"] == 1000
    assert res["particle_steps_per_s"] > 0 and set(res["paths"]) == {"csr", "stencil", "rows"}
    assert res["triad"]["1"]["GB_per_s"] > 0
    assert "fraction_of_triad" in res["paths"]["stencil"]["threads"]["1"]
