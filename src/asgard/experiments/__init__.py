"""The paper's experiments as data, and the machinery that trains, evaluates and reports them."""
