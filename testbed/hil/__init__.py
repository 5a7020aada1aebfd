"""The HIL loop: scenario files, the process orchestrator (`tfr-hil run`), link relay, monitor."""
