"""Other tools' formats: MATLAB ``.mat`` files of traces, tables, maps and
studies (``matlab``)."""
