from nadare.cli import app

app(prog_name="nadare")
