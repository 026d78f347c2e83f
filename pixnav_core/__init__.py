"""The toolkit's bottom layer, shared by ``pixnav_data``, ``pixnav_models`` and ``pixnav_bench``
and importing none of them: the one exception root and its branches (``errors``), the command
runner and its exit codes (``cli_run``), argparse helpers (``cli_args``), whole-or-nothing file
writes (``fileio``), output paths checked before the work (``outputs``), where work runs
(``executor``), where the shipped manifests are (``paths``), one writer per output folder
(``lock``) and SIGTERM handled as Ctrl-C (``interrupts``)."""
