# Log records to the console (stderr, beside the progress bar); each run also logs into its own run.log.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stderr
root:
  level: INFO
  handlers: [console]
disable_existing_loggers: false
loggers:
  torchrl:                    # its storage messages are not the run's news
    level: WARNING
