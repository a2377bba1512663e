"""The episode files the Rust conformance tests write for the reference
scripts: an `episode v...` line starts an episode; every other line
`KEY v1 v2 ...` appends the list [v1, v2, ...] to the episode's KEY; and
the float format of the scripts' replies."""


def read_episodes(path):
    """A list of episodes, each a dict: "episode" -> the header values,
    every other key -> the list of its lines' value lists, in file order."""
    eps = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                continue
            key, values = parts[0], [float(v) for v in parts[1:]]
            if key == "episode":
                eps.append({"episode": values})
            elif not eps:
                raise ValueError(f"{path}:{n}: `{key}` before the first `episode` line")
            else:
                eps[-1].setdefault(key, []).append(values)
    return eps


def fmt(values):
    """Floats written so the Rust side reads back exactly the same values."""
    return " ".join(repr(float(v)) for v in values)
