"""What a run writes: the report (JSON, HTML, figures), JUnit and Markdown, the traces
(.npz, .csv), written whole (staging), and the schemas of those files."""
