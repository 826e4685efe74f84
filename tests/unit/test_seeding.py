from emcluster_dist import seeding



def test_same_name_same_stream_and_names_separate_streams():
    a = seeding.rng(3, "eval", 1, 2, 3).random(5)
    assert (a == seeding.rng(3, "eval", 1, 2, 3).random(5)).all()
    assert not (a == seeding.rng(3, "eval", 1, 2, 4).random(5)).any()
    assert not (a == seeding.rng(3, "mstep", 1, 2, 3).random(5)).any()
    assert not (a == seeding.rng(4, "eval", 1, 2, 3).random(5)).any()
